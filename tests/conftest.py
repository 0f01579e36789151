"""Shared test helpers: tiny run overrides and a runner for the console commands (in a subprocess).

Everything here is small on purpose: 32 x 64 images, a 20 x 10 BEV, a ~70 k-parameter model, 8 training
samples, so a CLI run takes seconds on 2 cores.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

# Overrides of conf/train.yaml that make a run tiny (also usable for safemap-eval's data.* overrides).
TINY_TRAIN = (
    "data.image_size=[32,64]",
    "data.train_size=8",
    "data.val_size=4",
    "data.test_size=4",
    "data.batch_size=2",
    "data.num_workers=0",
    "data.cache_dir=null",
    "grid.resolution=3.0",
    "model.num_vec=10",
    "model.pv_channels=16",
    "model.bev_channels=16",
    "model.backbone_widths=[8,16,32]",
    "model.bev_mid_channels=16",
    "model.d_model=32",
    "model.num_layers=2",
    "model.num_heads=2",
    "model.ffn_dim=64",
    "model.heights=[0.0]",
    "scheduler.warmup_steps=1",
    "trainer.log_every_n_steps=1",
    "trainer.enable_progress_bar=false",
    "trainer.enable_model_summary=false",
)


def run_module(
    module: str, *args: str, timeout: float = 300, extra_pythonpath: str | None = None, check: bool = True
) -> subprocess.CompletedProcess:
    """``python -m <module> <args>`` from the repo root, output captured; fails the test with the output."""
    env = dict(os.environ)
    env.setdefault("OMP_NUM_THREADS", "1")
    env["HYDRA_FULL_ERROR"] = "1"
    if extra_pythonpath:
        env["PYTHONPATH"] = os.pathsep.join(p for p in (extra_pythonpath, env.get("PYTHONPATH")) if p)
    proc = subprocess.run(
        [sys.executable, "-m", module, *args],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    if check and proc.returncode != 0:
        pytest.fail(
            f"{module} {' '.join(args)} exited {proc.returncode}\n--- stdout\n{proc.stdout[-4000:]}\n"
            f"--- stderr\n{proc.stderr[-6000:]}"
        )
    return proc


@pytest.fixture(scope="session")
def tiny_train_overrides() -> tuple[str, ...]:
    return TINY_TRAIN


@pytest.fixture(scope="session")
def run_cli():
    """The :func:`run_module` helper, as a fixture (test modules do not import conftest)."""
    return run_module
