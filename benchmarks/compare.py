"""Side-by-side speed of this tree against another revision: interleaved rounds in one run, per-round ratios.

Machines differ several-fold in speed and a shared machine's speed drifts from minute to minute, so a speed-up
is only meaningful as a ratio measured side by side. This script checks the other revision out into a git
worktree (``.cache/compare/<sha>``, made once and reused), starts one worker process per revision for each
benchmark (the same interpreter; ``PYTHONPATH`` and the working directory point at that revision's tree, so
each runs its own code and its own ``conf/``), sets both up (model build, warm-up, any compilation: not timed)
and then times blocks in alternating order (A B, B A, ...) so both see the same machine. Per round it prints
both times and the ratio (other / this: > 1 means this tree is faster), and the ratio of the process CPU times
(steadier when other processes share the cores), finally the medians. Run the same revision against itself
(``--against HEAD``) to see how far the machine's noise alone moves the ratio.

Benchmarks (the demo configuration, ``experiment=demo`` of each tree's own config):

- ``train``: training steps of the Lightning module (``training_step`` + backward + gradient clipping + AdamW)
  on one fixed rendered batch; seconds per step.
- ``render``: ``SynthRoad`` training samples (scene, GT, cameras, tensors), new indices every block; seconds
  per sample.
- ``eval``: one model (random weights, fixed seed) evaluated over the demo's 7 conditions (full + each camera
  missing) on a fresh validation loader of ``--eval-scenes`` scenes, rendering and Chamfer AP included;
  seconds per evaluation.

    python benchmarks/compare.py [--against 65a266b] [--rounds 5] [--only train render eval] [--quick]

Exit status 0 (speed ratios are reported, not enforced: a target would depend on the machine's load).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
WORKER = HERE / "compare_worker.py"
DEFAULT_AGAINST = "65a266b"
KINDS = ("train", "render", "eval")


def _git(*args: str, cwd: Path) -> str:
    out = subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True)
    if out.returncode != 0:
        raise SystemExit(f"compare: git {' '.join(args)} failed: {out.stderr.strip() or out.stdout.strip()}")
    return out.stdout.strip()


def checkout(rev: str, cache: Path, repo: Path = ROOT) -> Path:
    """A worktree of ``rev`` of ``repo`` under ``cache`` (created once, detached, reused while its commit is
    the same)."""
    sha = _git("rev-parse", "--verify", f"{rev}^{{commit}}", cwd=repo)
    tree = cache / sha[:12]
    if (tree / ".git").exists() and _git("rev-parse", "HEAD", cwd=tree) == sha:
        return tree
    cache.mkdir(parents=True, exist_ok=True)
    _git("worktree", "prune", cwd=repo)
    _git("worktree", "add", "--force", "--detach", str(tree), sha, cwd=repo)
    return tree


class Worker:
    """A benchmark worker process of one tree: ``setup`` once, then ``run`` timed blocks on request."""

    def __init__(self, label: str, tree: Path, kind: str, options: dict, script: Path = WORKER) -> None:
        env = dict(os.environ, PYTHONPATH=str(tree / "src"), PYTHONUNBUFFERED="1")
        self.label = label
        self.proc = subprocess.Popen(
            [sys.executable, str(script), kind, json.dumps(options)],
            cwd=tree,
            env=env,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )

    def request(self, command: str) -> dict:
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()
        while True:
            line = self.proc.stdout.readline()
            if not line:
                raise SystemExit(f"compare: the {self.label} worker exited (code {self.proc.wait()})")
            if line.startswith("@@"):
                return json.loads(line[2:])

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.request("quit")
            except SystemExit:
                pass
            try:
                self.proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                self.proc.kill()


def compare(
    kind: str, trees: dict[str, Path], rounds: int, options: dict, script: Path = WORKER
) -> tuple[list[float], list[float]]:
    """Per-round ratios (other time / this time) of one benchmark: wall time and process CPU time.

    ``trees`` maps ``this`` and ``other`` to tree roots; ``script`` is the worker (``compare_worker.py``).
    """
    labels = list(trees)
    workers = {}
    try:
        for label in labels:  # set up one after the other so neither's setup slows the other's
            workers[label] = Worker(label, trees[label], kind, options, script)
            info = workers[label].request("setup")
            print(f"  {label:>8}: set up in {info['setup_s']:.1f} s ({info.get('detail', '')})", flush=True)
        ratios, cpu_ratios = [], []
        unit = options["units"][kind]
        for r in range(rounds):
            order = labels if r % 2 == 0 else labels[::-1]
            res = {label: workers[label].request("run") for label in order}
            t = {k: v["seconds"] for k, v in res.items()}
            c = {k: v["cpu_seconds"] for k, v in res.items()}
            ratios.append(t["other"] / t["this"])
            cpu_ratios.append(c["other"] / c["this"])
            print(
                f"  round {r + 1}: this {t['this'] * 1e3:8.1f} ms/{unit}   other {t['other'] * 1e3:8.1f} "
                f"ms/{unit}   ratio {ratios[-1]:5.2f}   (CPU time ratio {cpu_ratios[-1]:5.2f})",
                flush=True,
            )
        return ratios, cpu_ratios
    finally:
        for w in workers.values():
            w.close()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--against", default=DEFAULT_AGAINST, help=f"the other revision (default {DEFAULT_AGAINST})"
    )
    parser.add_argument("--rounds", type=int, default=5, help="timed rounds per benchmark (default 5)")
    parser.add_argument("--only", nargs="*", choices=KINDS, default=list(KINDS))
    parser.add_argument("--quick", action="store_true", help="3 rounds, smaller blocks")
    parser.add_argument(
        "--train-steps", type=int, default=None, help="training steps per block (default 4, quick 2)"
    )
    parser.add_argument(
        "--render-samples", type=int, default=None, help="samples per block (default 16, quick 8)"
    )
    parser.add_argument(
        "--eval-scenes", type=int, default=None, help="validation scenes (default 16, quick 8)"
    )
    parser.add_argument("--cache", default=str(ROOT / ".cache" / "compare"), help="where the worktrees go")
    args = parser.parse_args(argv)
    rounds = 3 if args.quick and args.rounds == 5 else args.rounds
    if rounds < 1:
        raise SystemExit("compare: --rounds must be >= 1")
    options = {
        "train_steps": args.train_steps or (2 if args.quick else 4),
        "render_samples": args.render_samples or (8 if args.quick else 16),
        "eval_scenes": args.eval_scenes or (8 if args.quick else 16),
        "units": {"train": "step", "render": "sample", "eval": "evaluation"},
    }
    other = checkout(args.against, Path(args.cache))
    trees = {"this": ROOT, "other": other}
    head = _git("rev-parse", "--short", "HEAD", cwd=ROOT)
    dirty = (
        " + uncommitted changes" if _git("status", "--porcelain", "--untracked-files=no", cwd=ROOT) else ""
    )
    print(
        f"compare: this = {ROOT} ({head}{dirty}), other = {args.against} ({other}); ratio = other / "
        "this time "
        f"(> 1: this is faster); {rounds} interleaved rounds",
        flush=True,
    )
    summary = {}
    for kind in args.only:
        print(f"\n[{kind}]", flush=True)
        t0 = time.perf_counter()
        ratios, cpu_ratios = compare(kind, trees, rounds, options)
        summary[kind] = (statistics.median(ratios), statistics.median(cpu_ratios))
        print(
            f"  median ratio {summary[kind][0]:.2f} (min {min(ratios):.2f}, max {max(ratios):.2f}); CPU time "
            f"{summary[kind][1]:.2f}; in {time.perf_counter() - t0:.0f} s",
            flush=True,
        )
    print(
        f"\nspeed-up vs {args.against} (median wall-time ratio; CPU-time ratio): "
        + ", ".join(f"{k} {w:.2f}x ({c:.2f}x)" for k, (w, c) in summary.items())
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
