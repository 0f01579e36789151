"""The wheel carries the Hydra configs: installed outside the repository it composes a config and trains."""

from __future__ import annotations

import os
import shutil
import site
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def _run(cmd, cwd, env=None, timeout=600):
    proc = subprocess.run(
        [str(c) for c in cmd], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout
    )
    if proc.returncode != 0:
        pytest.fail(
            f"{' '.join(map(str, cmd))} exited {proc.returncode}\n--- stdout\n{proc.stdout[-4000:]}\n"
            f"--- stderr\n{proc.stderr[-6000:]}"
        )
    return proc


def _build_wheel(tmp: Path) -> Path:
    """``pip wheel`` of a copy of the sources (no build isolation, no index: offline, repo left untouched)."""
    tree = tmp / "source"
    tree.mkdir()
    ignore = shutil.ignore_patterns("__pycache__", "*.egg-info", "build", "dist")
    for name in ("pyproject.toml", "setup.py", "README.md"):
        shutil.copy2(REPO / name, tree / name)
    for name in ("src", "conf"):
        shutil.copytree(REPO / name, tree / name, ignore=ignore)
    _run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "--no-index",
            "-q",
            "-w",
            tmp / "dist",
            tree,
        ],
        cwd=tmp,
    )
    (wheel,) = (tmp / "dist").glob("safemap_geo-*.whl")
    return wheel


def _venv_with_wheel(tmp: Path, wheel: Path) -> Path:
    """A fresh venv with only the wheel installed; a .pth lends it this interpreter's packages (torch, ...).

    The .pth is added after the install, so pip never sees (or touches) the packages it lends.
    """
    venv = tmp / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", venv], cwd=tmp)
    py = venv / "bin" / "python"
    _run(
        [sys.executable, "-m", "pip", "--python", py, "install", "--no-deps", "--no-index", "-q", wheel],
        cwd=tmp,
    )
    purelib = _run(
        [py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], cwd=tmp
    ).stdout.strip()
    lent = dict.fromkeys(
        [sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"], *site.getsitepackages()]
    )
    (Path(purelib) / "_lent_site_packages.pth").write_text("\n".join(lent) + "\n")
    return venv


@pytest.mark.slow
def test_wheel_ships_the_configs_and_trains_outside_the_repository(tmp_path, tiny_train_overrides):
    wheel = _build_wheel(tmp_path)
    venv = _venv_with_wheel(tmp_path, wheel)
    work = tmp_path / "elsewhere"
    work.mkdir()
    env = {
        k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "SAFEMAP_CONFIG_DIR", "VIRTUAL_ENV")
    }
    env.update(OMP_NUM_THREADS="1", HYDRA_FULL_ERROR="1")

    where = _run(
        [
            venv / "bin" / "python",
            "-c",
            "import safemap_geo, safemap_geo.utils.paths as p; "
            "print(safemap_geo.__file__); print(p.config_dir())",
        ],
        cwd=work,
        env=env,
    ).stdout.split()
    assert all(Path(w).is_relative_to(venv) for w in where), where  # the installed copy, its own configs
    assert (Path(where[1]) / "experiment" / "demo.yaml").is_file()

    # the shipped configs compose, and a user's own config folder on Hydra's search path adds an experiment
    mine = tmp_path / "my_conf" / "experiment"
    mine.mkdir(parents=True)
    (mine / "mine.yaml").write_text(
        "# @package _global_\ndefaults:\n  - override /model: safemap\n\nmodel_name: from-my-conf\n"
    )
    job = _run(
        [
            venv / "bin" / "safemap-train",
            "--cfg",
            "job",
            f"hydra.searchpath=[file://{tmp_path / 'my_conf'}]",
            "experiment=mine",
        ],
        cwd=work,
        env=env,
    ).stdout
    assert "model_name: from-my-conf" in job and "_target_: safemap_geo.models.safemap.SafeMap" in job
    assert "_target_: safemap_geo.data.SynthRoadDataModule" in job and "max_steps:" in job  # shipped defaults

    run = work / "run"
    _run(
        [
            venv / "bin" / "safemap-train",
            *tiny_train_overrides,
            "trainer.max_steps=2",
            "trainer.val_check_interval=2",
            "eval_after.enabled=true",
            "eval_after.conditions=[full]",
            "eval_after.num_vis=0",
            f"hydra.run.dir={run}",
        ],
        cwd=work,
        env=env,
    )
    assert (run / "checkpoints" / "last.ckpt").is_file() and (run / "report.json").is_file()
    assert not (REPO / "build").exists()  # the repository's tree was not built in
