"""Tests of safemap_geo.geometry.lift."""

from __future__ import annotations

import math

import pytest
import torch

from safemap_geo.geometry import (
    BevGrid,
    BevLifter,
    CameraRig,
    bev_sampling_grid,
    clear_lift_cache,
    lift_to_bev,
    lift_with_grid,
)

H_IMG, W_IMG = 32, 64
HFOV = 80.0
YAWS = (0.0, 60.0)
GRID = BevGrid((-10, 10), (-10, 10), 1.0)


def _rig() -> CameraRig:
    return CameraRig.from_yaws(["A", "B"], list(YAWS), (H_IMG, W_IMG), hfov_deg=HFOV, height=1.5)


def _sees_by_hand(yaw_deg: float, x: float, y: float, z: float, min_depth: float = 0.1) -> bool:
    """A level pinhole camera at (0, 0, 1.5) looking along yaw, written out without any library."""
    f = (W_IMG / 2) / math.tan(math.radians(HFOV) / 2)
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    depth = x * c + y * s
    right = x * s - y * c
    down = 1.5 - z
    if depth <= min_depth:
        return False
    du, dv = f * right / depth, f * down / depth  # offsets from the principal point ((W-1)/2, (H-1)/2)
    return -W_IMG / 2 <= du < W_IMG / 2 and -H_IMG / 2 <= dv < H_IMG / 2


def _expected_coverage(heights, cameras=(0, 1)) -> torch.Tensor:
    centres = GRID.cell_centres(dtype=torch.float64)
    hb, wb = GRID.shape
    out = torch.zeros(hb, wb)
    for r in range(hb):
        for col in range(wb):
            x, y = centres[r, col].tolist()
            out[r, col] = sum(_sees_by_hand(YAWS[k], x, y, z) for k in cameras for z in heights)
    return out


@pytest.mark.parametrize("heights", [(0.0,), (0.0, 1.0)])
def test_coverage_by_hand_two_cameras(heights):
    rig = _rig()
    feats = torch.zeros(1, 2, 4, 8, 16)
    _, coverage = lift_to_bev(feats, rig, GRID, heights=heights)
    expected = _expected_coverage(heights)
    assert coverage.shape == (1, 20, 20)
    assert torch.equal(coverage[0], expected)
    assert (expected == 2 * len(heights)).any() and (expected == 0).any()  # overlap and blind cells exist


def test_masked_mean_of_constant_views():
    rig = _rig()
    feats = torch.ones(1, 2, 3, 8, 16)
    feats[:, 1] = 3.0
    bev, coverage = lift_to_bev(feats, rig, GRID)
    only_a = _expected_coverage((0.0,), (0,)) > 0
    only_b = _expected_coverage((0.0,), (1,)) > 0
    both, none = only_a & only_b, ~(only_a | only_b)
    assert torch.allclose(bev[0, :, both], torch.full_like(bev[0, :, both], 2.0))
    assert torch.allclose(bev[0, :, only_a & ~only_b], torch.ones_like(bev[0, :, only_a & ~only_b]))
    assert torch.allclose(bev[0, :, only_b & ~only_a], torch.full_like(bev[0, :, only_b & ~only_a], 3.0))
    assert (bev[0, :, none] == 0).all() and (coverage[0][none] == 0).all()


def test_missing_view_never_contributes():
    rig = _rig()
    g = torch.Generator().manual_seed(0)
    feats = torch.rand(2, 2, 3, 8, 16, generator=g, requires_grad=True)
    mask = torch.tensor([[True, False], [True, True]])
    bev, coverage = lift_to_bev(feats, rig, GRID, view_mask=mask)
    # the masked view's values do not matter
    other = feats.detach().clone()
    other[0, 1] = 1e6
    bev2, _ = lift_to_bev(other, rig, GRID, view_mask=mask)
    assert torch.equal(bev[0], bev2[0])
    # it is the single-camera lift of the available view, and its gradient is exactly zero
    bev_a, cov_a = lift_to_bev(feats[:1, :1].detach(), rig.subset(["A"]), GRID)
    assert torch.allclose(bev[0], bev_a[0], atol=1e-4) and torch.equal(coverage[0], cov_a[0])
    bev[0].sum().backward()
    assert (feats.grad[0, 1] == 0).all() and feats.grad[0, 0].abs().sum() > 0
    assert torch.equal(coverage[1], _expected_coverage((0.0,)))


def test_all_views_missing_gives_zero():
    feats = torch.rand(1, 2, 3, 8, 16)
    bev, coverage = lift_to_bev(feats, _rig(), GRID, view_mask=torch.zeros(1, 2, dtype=torch.bool))
    assert (bev == 0).all() and (coverage == 0).all()


def test_cache_and_module_agree_with_recomputation():
    clear_lift_cache()
    rig = CameraRig.nuscenes((96, 176))
    grid = BevGrid(resolution=1.2)
    feats = torch.randn(2, 6, 5, 6, 11, generator=torch.Generator().manual_seed(2))
    mask = torch.tensor([[True] * 6, [False, True, True, True, True, True]])
    a, ca = lift_to_bev(feats, rig, grid, heights=(0.0, 1.0), view_mask=mask)
    b, cb = lift_to_bev(feats, rig, grid, heights=(0.0, 1.0), view_mask=mask)
    c, cc = lift_to_bev(feats, rig, grid, heights=(0.0, 1.0), view_mask=mask, use_cache=False)
    lifter = BevLifter(rig, grid, heights=(0.0, 1.0))
    d, cd = lifter(feats, mask)
    assert torch.equal(a, b) and torch.allclose(a, c, atol=1e-4) and torch.allclose(a, d, atol=1e-4)
    assert torch.equal(ca, cc) and torch.equal(ca, cd)
    # the compacted plan equals the dense reference (every camera at every cell)
    e, ce = lift_with_grid(feats, *bev_sampling_grid(rig, grid, (0.0, 1.0), dtype=torch.float32), mask)
    assert torch.allclose(a, e, atol=1e-4) and torch.equal(ca, ce)  # float32 band coordinates
    assert a.shape == (2, 5, 50, 25) and ca.max() > 1
    # buffers follow the module, and are not saved
    assert "points" not in lifter.state_dict() and len(lifter.state_dict()) == 0
    lifter64 = lifter.double()
    assert lifter64.points.dtype == torch.float64 and lifter64.valid.dtype == torch.bool
    assert lifter64.camera.dtype == torch.long and lifter64.points.shape == (
        4,
        50 * 25,
        2,
    )  # K = 2 cameras x 2 heights


def test_sampling_grid_is_pixel_centre_normalised():
    rig = CameraRig.from_yaws(["F"], [0.0], (20, 40), hfov_deg=90.0, height=0.5)
    grid = BevGrid((0.5, 8.5), (-2, 2), 1.0)
    g, valid = bev_sampling_grid(rig, grid)
    # the cell centre (x, y) = (2.0, 0.5) m on the ground, camera 0.5 m high: u = cx - f * 0.5 / 2; v = cy + f
    # * 0.5 / 2
    row = int(grid.metric_to_cell(torch.tensor([2.0, 0.5]))[0].round())
    col = int(grid.metric_to_cell(torch.tensor([2.0, 0.5]))[1].round())
    f = float(rig.intrinsics[0, 0, 0])
    u = 19.5 + f * (-0.5) / 2.0
    v = 9.5 + f * 0.5 / 2.0
    assert bool(valid[0, 0, row, col])
    assert torch.allclose(
        g[0, row, col].double(), torch.tensor([(u + 0.5) / 40 * 2 - 1, (v + 0.5) / 20 * 2 - 1]).double()
    )


def test_gradcheck_features_and_calibration():
    rig = _rig()
    grid = BevGrid((-10, 10), (-10, 10), 5.0)
    feats = torch.rand(1, 2, 2, 4, 6, dtype=torch.float64, requires_grad=True)
    mask = torch.tensor([[True, True]])

    def fn(f):
        return lift_to_bev(f, rig, grid, heights=(0.0, 0.7), view_mask=mask)[0]

    assert torch.autograd.gradcheck(fn, (feats,), eps=1e-6, atol=1e-6)
    # without the cache the lift also carries gradients to the calibration
    K = rig.intrinsics.clone().requires_grad_(True)
    moving = CameraRig(rig.names, K, rig.ego_T_cam, rig.image_size)
    bev, _ = lift_to_bev(feats.detach(), moving, grid, use_cache=False)
    bev.sum().backward()
    assert torch.isfinite(K.grad).all() and K.grad.abs().sum() > 0


@pytest.mark.parametrize(
    ("feats", "mask", "message"),
    [
        (torch.zeros(2, 3, 8, 16), None, r"features must have shape \(B, N, C, h, w\)"),
        (torch.zeros(1, 3, 2, 8, 16), None, "features have 3 views but the rig has 2 cameras"),
        (torch.full((1, 2, 2, 8, 16), float("nan")), None, "features contain NaN or inf"),
        (torch.zeros(1, 2, 2, 8, 16), torch.ones(1, 2), "view_mask must be a bool tensor"),
        (
            torch.zeros(1, 2, 2, 8, 16),
            torch.ones(2, dtype=torch.bool),
            r"view_mask must have shape \(B, N\) = \(1, 2\)",
        ),
    ],
)
def test_validation(feats, mask, message):
    with pytest.raises(ValueError, match=message):
        lift_to_bev(feats, _rig(), GRID, view_mask=mask)
    with pytest.raises(ValueError, match=message):
        BevLifter(_rig(), GRID)(feats, mask)


def test_validation_heights_and_types():
    feats = torch.zeros(1, 2, 2, 8, 16)
    with pytest.raises(ValueError, match="heights must contain at least one height"):
        lift_to_bev(feats, _rig(), GRID, heights=())
    with pytest.raises(ValueError, match="heights must be finite"):
        lift_to_bev(feats, _rig(), GRID, heights=(float("nan"),))
    with pytest.raises(ValueError, match="grid must be a BevGrid"):
        lift_to_bev(feats, _rig(), (20, 20))
