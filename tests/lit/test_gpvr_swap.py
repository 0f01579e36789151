"""The feature swap in the benchmark (lit/benchmark.py) and its labels (lit/feature_swap.py)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf
from tiny_models import GPVR_TINY, TINY, images_only

from safemap_geo.geometry import BevGrid, CameraRig
from safemap_geo.lit.benchmark import run_benchmark
from safemap_geo.lit.conditions import expand_conditions
from safemap_geo.lit.feature_swap import apply_gpvr_swap, swap_label, swap_mode
from safemap_geo.models import MapTRLite
from safemap_geo.models.safemap import SafeMap

LINE = np.stack([np.linspace(-20, 20, 10), np.full(10, 2.0)], 1).astype(np.float32)
RIG, GRID = CameraRig.nuscenes((32, 96)).to(dtype=torch.float32), BevGrid(resolution=3.0)


@pytest.fixture()
def safemap():
    torch.manual_seed(0)
    return SafeMap(RIG, GRID, gpvr=GPVR_TINY, **TINY).eval()


def _loader():
    g = torch.Generator().manual_seed(1)
    return [
        {
            "images": torch.rand(2, 6, 3, 32, 96, generator=g),
            "gt_pts": [[LINE], [LINE]],
            "gt_labels": [torch.tensor([2])] * 2,
            "meta": [{"index": 0}, {"index": 1}],
        }
    ]


def _scores(result, name):
    return np.stack([np.asarray(p["scores"]) for p in result.predictions[name]])


def _points(result, name):
    return np.stack([np.asarray(p["pts"]) for p in result.predictions[name]])


def test_the_oracle_scores_every_view_condition_as_the_complete_views(safemap):
    conds = expand_conditions(["full", "missing:CAM_FRONT", "missing:CAM_BACK", "random:3"], RIG.names)
    plain = run_benchmark(safemap, _loader(), conds, RIG.names, GRID, top_k=5)
    safemap.set_feature_swap("oracle")
    oracle = run_benchmark(safemap, _loader(), conds, RIG.names, GRID, top_k=5, condition_batch=2)
    full = _scores(oracle, "full")
    np.testing.assert_array_equal(full, _scores(plain, "full"))  # no view missing: nothing to swap
    for name in map(str, conds[1:]):
        np.testing.assert_allclose(_scores(oracle, name), full, rtol=1e-5, atol=1e-7)
        np.testing.assert_allclose(_points(oracle, name), _points(oracle, "full"), atol=1e-4)
        # G-PVR's own reconstruction differs
        assert np.abs(_scores(plain, name) / full - 1).max() > 1e-3


def test_the_mean_swap_scores_the_same_from_shared_features_and_from_images(safemap):
    conds = expand_conditions(["missing", "random:2"], RIG.names)
    plain = run_benchmark(safemap, _loader(), conds, RIG.names, GRID, top_k=5)
    safemap.set_feature_swap("mean", torch.randn(6, 16, *safemap.pv_size, generator=torch.Generator()))
    shared = run_benchmark(safemap, _loader(), conds, RIG.names, GRID, top_k=5)
    direct = run_benchmark(images_only(safemap), _loader(), conds, RIG.names, GRID, top_k=5)
    for name in map(str, conds):
        np.testing.assert_allclose(_scores(shared, name), _scores(direct, name), atol=1e-5)
    assert not np.allclose(_scores(shared, "missing:CAM_FRONT"), _scores(plain, "missing:CAM_FRONT"))


def test_the_oracles_refuse_corruption_conditions(safemap):
    safemap.set_feature_swap("oracle_covered")
    conds = expand_conditions(["missing:CAM_FRONT", "corruption:fog:easy"], RIG.names)
    with pytest.raises(ValueError, match="view-dropping conditions only"):
        run_benchmark(safemap, _loader(), conds, RIG.names, GRID)


def _cfg(**ev):
    return OmegaConf.create({"ckpt_path": "run.ckpt", "eval": {"disable_gpvr": False, **ev}})


def test_labels_and_config_errors(safemap):
    assert swap_label("safemap-image", "none") == "safemap-image"
    assert swap_label("safemap-image", "oracle_covered") == "safemap-image@oracle_covered"
    assert swap_label("safemap-image@oracle", "oracle") == "safemap-image@oracle"  # already named
    assert swap_label("safemap-image@oracle", "mean") == "safemap-image@oracle@mean"
    assert swap_mode(_cfg()) == "none" and swap_mode(_cfg(gpvr_swap="oracle")) == "oracle"
    with pytest.raises(ValueError, match="eval.gpvr_swap: unknown G-PVR swap mode 'perfect'"):
        swap_mode(_cfg(gpvr_swap="perfect"))
    with pytest.raises(ValueError, match="disable_gpvr"):
        swap_mode(_cfg(gpvr_swap="mean", disable_gpvr=True))
    torch.manual_seed(0)
    baseline = MapTRLite(RIG, GRID, **TINY)
    with pytest.raises(ValueError, match="not a SafeMap checkpoint with G-PVR"):
        apply_gpvr_swap(baseline, _cfg(gpvr_swap="oracle"), datamodule=None)
    assert apply_gpvr_swap(baseline, _cfg(gpvr_swap="none"), datamodule=None) == "none"
    assert apply_gpvr_swap(safemap, _cfg(gpvr_swap="oracle"), datamodule=None) == "oracle"
    assert safemap.feature_swap.mode == "oracle"
