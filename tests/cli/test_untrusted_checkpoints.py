"""Checkpoints from someone else are data: crafted ones are refused before anything runs or any file
changes."""

import copy
import hashlib

import pytest
import torch

from safemap_geo.lit.checkpoint import load_checkpoint
from safemap_geo.lit.evaluation import load_trained
from safemap_geo.utils.io import UnsafeFileError


class _Payload:
    """Unpickling this copies ``src`` over ``dst``: it changes a file if anything runs it."""

    def __init__(self, src, dst):
        self.args = (str(src), str(dst))

    def __reduce__(self):
        import shutil

        return (shutil.copyfile, self.args)


@pytest.fixture()
def sandbox(tmp_path):
    """A folder with a file an attacker would like to change, and the names of files they would like to
    create."""
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    return tmp_path


def _snapshot(root, skip=()):
    out = {}
    for p in sorted(root.rglob("*")):
        if p.is_file() and not any(s in p.parents for s in skip):
            out[p.relative_to(root).as_posix()] = (
                hashlib.sha256(p.read_bytes()).hexdigest(),
                p.stat().st_mtime_ns,
            )
    return out


def _craft(trained_run, path, edit=None, **extra):
    ckpt = copy.deepcopy(load_checkpoint(trained_run / "checkpoints" / "last.ckpt"))
    if edit is not None:
        edit(ckpt["run_config"])
    ckpt.update(extra)
    torch.save(ckpt, path)
    return path


def _edits(sb):
    victim, copied = str(sb / "victim.txt"), str(sb / "copied.txt")
    return {
        "copyfile": lambda c: c.update(model={"_target_": "shutil.copyfile", "_args_": [victim, copied]}),
        "io_open": lambda c: c.update(model={"_target_": "io.open", "_args_": [victim, "w"]}),
        "in_package_not_a_model": lambda c: c.update(
            model={"_target_": "safemap_geo.utils.io.atomic_write_text", "path": victim, "text": ""}
        ),
        "nested_in_model": lambda c: c["model"].update(
            rig={"_target_": "shutil.copyfile", "src": victim, "dst": copied}
        ),
        "nested_in_data": lambda c: c["data"].update(
            rig={"_target_": "io.open", "file": victim, "mode": "w"}
        ),
        "grid": lambda c: c.update(grid={"_target_": "io.open", "_args_": [victim, "w"]}),
    }


@pytest.mark.parametrize(
    "case",
    ["pickle", "copyfile", "io_open", "in_package_not_a_model", "nested_in_model", "nested_in_data", "grid"],
)
@pytest.mark.slow
def test_crafted_checkpoints_are_refused_and_change_nothing(trained_run, sandbox, case):
    before = _snapshot(sandbox)
    path = sandbox / f"evil_{case}.ckpt"
    if case == "pickle":
        _craft(trained_run, path, hook=_Payload(sandbox / "victim.txt", sandbox / "copied.txt"))
        expected, match = UnsafeFileError, r"evil_pickle.ckpt: refused: .*pickled Python objects"
    else:
        _craft(trained_run, path, _edits(sandbox)[case])
        expected, match = UnsafeFileError, r"evil_.*\.ckpt: refused to build .*_target_: .*nothing was called"
    before[path.relative_to(sandbox).as_posix()] = _snapshot(sandbox)[path.name]
    with pytest.raises(expected, match=match):
        load_trained(path)
    assert _snapshot(sandbox) == before
    assert (sandbox / "victim.txt").read_text() == "precious" and not (sandbox / "copied.txt").exists()


@pytest.mark.slow
def test_safemap_eval_touches_no_file_outside_its_run_dir(trained_run, sandbox, run_cli):
    """Refused checkpoints fail with the reason; a vetted one evaluates without following its saved paths."""
    edits = _edits(sandbox)
    crafted = {
        case: _craft(trained_run, sandbox / f"evil_{case}.ckpt", edits[case]) for case in ("nested_in_model",)
    }  # the other crafts are refused by the same load_trained (above)

    def paths_elsewhere(c):  # a legitimate model, but a sample cache outside the run dir
        c["data"]["cache_dir"] = str(sandbox / "their_cache")

    crafted["paths"] = _craft(trained_run, sandbox / "paths.ckpt", paths_elsewhere)
    runs = {case: sandbox / "runs" / case for case in crafted}
    before = _snapshot(sandbox, skip=list(runs.values()))
    for case, ckpt in crafted.items():
        proc = run_cli(
            "safemap_geo.cli.evaluate",
            f"ckpt_path={ckpt}",
            f"hydra.run.dir={runs[case]}",
            "eval.conditions=[full]",
            "eval.num_vis=0",
            check=case == "paths",
        )
        if case != "paths":
            assert proc.returncode != 0
            assert "refused to build model" in proc.stderr and "nothing was called" in proc.stderr
    assert _snapshot(sandbox, skip=list(runs.values())) == before
    assert not (sandbox / "copied.txt").exists() and not (sandbox / "their_cache").exists()
    assert (runs["paths"] / "report.json").is_file()
