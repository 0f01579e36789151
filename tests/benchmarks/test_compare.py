"""benchmarks/compare.py: the other revision's worktree, and interleaved rounds with per-round ratios."""

from __future__ import annotations

import importlib.util
import subprocess
from pathlib import Path

import pytest

COMPARE = Path(__file__).resolve().parents[2] / "benchmarks" / "compare.py"

# a stand-in worker: replies like compare_worker.py, with the time per unit read from the tree's speed.txt
FAKE_WORKER = """
import json, sys, time
from pathlib import Path
seconds = float(Path("speed.txt").read_text())
for line in sys.stdin:
    cmd = line.strip()
    if cmd == "setup":
        print("noise that is not a reply")
        out = {"setup_s": 0.0, "detail": "fake"}
    elif cmd == "run":
        out = {"seconds": seconds, "cpu_seconds": seconds / 2}
    else:
        out = {}
    print("@@" + json.dumps(out), flush=True)
    if cmd == "quit":
        break
"""


def _module():
    spec = importlib.util.spec_from_file_location("compare", COMPARE)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _git(repo: Path, *args: str) -> str:
    return subprocess.run(["git", *args], cwd=repo, check=True, capture_output=True, text=True).stdout.strip()


def test_checkout_makes_a_worktree_of_the_revision_once(tmp_path):
    compare = _module()
    repo = tmp_path / "repo"
    repo.mkdir()
    _git(repo, "init", "-q")
    for text in ("old", "new"):
        (repo / "f.txt").write_text(text)
        _git(repo, "add", "f.txt")
        _git(repo, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", text)
    tree = compare.checkout("HEAD~1", tmp_path / "cache", repo=repo)
    assert (tree / "f.txt").read_text() == "old"
    assert compare.checkout("HEAD~1", tmp_path / "cache", repo=repo) == tree  # reused
    with pytest.raises(SystemExit, match="git rev-parse"):
        compare.checkout("no-such-rev", tmp_path / "cache", repo=repo)


def test_compare_interleaves_rounds_and_reports_other_over_this(tmp_path, capsys):
    compare = _module()
    script = tmp_path / "worker.py"
    script.write_text(FAKE_WORKER)
    trees = {}
    for label, seconds in (("this", "0.5"), ("other", "1.5")):
        trees[label] = tmp_path / label
        trees[label].mkdir()
        (trees[label] / "speed.txt").write_text(seconds)
    options = {"units": {"train": "step"}}
    ratios, cpu = compare.compare("train", trees, 3, options, script=script)
    assert ratios == pytest.approx([3.0] * 3) and cpu == pytest.approx([3.0] * 3)
    out = capsys.readouterr().out
    assert out.count("round ") == 3 and out.count("(CPU time ratio  3.00)") == 3
