"""Shared test helpers: the nuScenes rig, BEV grid and tiny model the unit tests build; tiny run overrides
and a runner for the console commands (in a subprocess).

Everything here is small on purpose. Unit tests: 32 x 96 images, a 20 x 10 BEV (3 m cells), a ~10 k-parameter
model (tests/tiny_models.py). CLI runs: 32 x 64 images, a ~70 k-parameter model, 8 training samples, so a run
takes seconds on 2 cores.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from tiny_models import GPVR_TINY, TINY

from safemap_geo.geometry import BevGrid, CameraRig
from safemap_geo.models.maptr import MapTRLite
from safemap_geo.models.safemap import SafeMap

REPO = Path(__file__).resolve().parents[1]


# ---------------------------------------------------------------------------------------- unit-test objects
@pytest.fixture(scope="module")
def rig() -> CameraRig:
    """The nuScenes rig at 32 x 96 pixels, float32 (the models' dtype)."""
    return CameraRig.nuscenes((32, 96)).to(dtype=torch.float32)


@pytest.fixture(scope="module")
def rig_float64() -> CameraRig:
    """The nuScenes rig at 32 x 96 pixels in its own float64 (geometry and calibration checks)."""
    return CameraRig.nuscenes((32, 96))


@pytest.fixture(scope="module")
def rig_32x88() -> CameraRig:
    """The nuScenes rig at 32 x 88 pixels, float32: a width that is not a multiple of 16 (11 PV columns at
    stride 8)."""
    return CameraRig.nuscenes((32, 88)).to(dtype=torch.float32)


@pytest.fixture(scope="module")
def grid() -> BevGrid:
    """The default 60 m x 30 m map window in 3 m cells (20 x 10)."""
    return BevGrid(resolution=3.0)


@pytest.fixture(scope="module")
def tiny_model(rig, grid):
    """Builds the tiny model on ``rig`` and ``grid``, seeded: ``tiny_model("baseline" | "safemap", seed=0,
    gpvr=None, **overrides)``; ``gpvr`` updates :data:`tiny_models.GPVR_TINY`, ``overrides`` update
    :data:`tiny_models.TINY` (or add model options)."""

    def build(kind: str = "baseline", *, seed: int = 0, gpvr: dict | None = None, **overrides):
        torch.manual_seed(seed)
        options = {**TINY, **overrides}
        if kind == "baseline":
            return MapTRLite(rig, grid, **options)
        if kind == "safemap":
            return SafeMap(rig, grid, gpvr={**GPVR_TINY, **(gpvr or {})}, **options)
        raise ValueError(f"tiny_model: kind must be 'baseline' or 'safemap', got {kind!r}")

    return build


# ------------------------------------------------------------------------------------------------ CLI runs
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
