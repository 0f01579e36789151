"""Tests of safemap_geo.models.bev_encoder."""

from __future__ import annotations

import copy

import pytest
import torch

from safemap_geo.geometry import BevGrid, lift_to_bev
from safemap_geo.models.bev_encoder import BEVEncoder, SparseLifter

GRID = BevGrid(resolution=1.5)
HEIGHTS = (-0.5, 0.0, 1.0)


def _mask():
    return torch.tensor([[True] * 6, [False, True, True, False, True, True]])


def test_sparse_lifter_equals_the_geometry_core_lifting(rig_32x88):
    torch.manual_seed(0)
    feats = torch.randn(2, 6, 5, 4, 11, dtype=torch.float64)
    lifter = SparseLifter(rig_32x88, GRID, HEIGHTS, mode="mean")
    for mask in (None, _mask()):
        ref, ref_cov = lift_to_bev(feats, rig_32x88, GRID, HEIGHTS, view_mask=mask)
        bev, cov = lifter(feats, mask)
        assert bev.shape == (2, 5, *GRID.shape) and bev.dtype == torch.float64
        assert torch.allclose(bev, ref, atol=1e-10) and torch.equal(cov, ref_cov.to(cov))
    # far fewer samples than N * Z * cells
    assert lifter.num_pairs < 6 * len(HEIGHTS) * GRID.shape[0] * GRID.shape[1] / 3


def test_stacked_heights_are_per_height_lifts_and_sum_is_their_sum(rig_32x88):
    torch.manual_seed(0)
    feats = torch.randn(2, 6, 5, 4, 11, dtype=torch.float64)
    stacked, cov = SparseLifter(rig_32x88, GRID, HEIGHTS, mode="stack")(feats, _mask())
    assert stacked.shape == (2, 5 * len(HEIGHTS), *GRID.shape)
    refs = []
    for z, height in enumerate(HEIGHTS):
        ref, _ = lift_to_bev(feats, rig_32x88, GRID, (height,), view_mask=_mask())
        assert torch.allclose(stacked[:, z * 5 : (z + 1) * 5], ref, atol=1e-10)
        refs.append(ref)
    # "sum" of per-height features: height z reads features[:, :, z]
    per_height = torch.stack([feats, 2 * feats, -feats], dim=2)
    summed, _ = SparseLifter(rig_32x88, GRID, HEIGHTS, mode="sum")(per_height, _mask())
    assert torch.allclose(summed, refs[0] + 2 * refs[1] - refs[2], atol=1e-10)


def test_masked_view_is_never_read(rig_32x88):
    feats = torch.randn(1, 6, 5, 4, 11, requires_grad=True)
    mask = torch.tensor([[True, False, True, True, True, True]])
    lifter = SparseLifter(rig_32x88, GRID, HEIGHTS)
    bev, _ = lifter(feats, mask)
    bev.sum().backward()
    assert feats.grad[0, 1].abs().sum() == 0 and feats.grad[0, 0].abs().sum() > 0
    changed = feats.detach().clone()
    changed[0, 1] = 1e3
    assert torch.equal(lifter(changed, mask)[0], bev.detach())


def test_lifter_copies_and_rebuilds_its_matrices(rig_32x88):
    lifter = SparseLifter(rig_32x88, GRID, HEIGHTS)
    feats = torch.randn(1, 6, 5, 4, 11)
    a = lifter(feats)[0]
    clone = copy.deepcopy(lifter)
    assert torch.equal(clone(feats)[0], a)
    assert torch.allclose(
        lifter(feats.double())[0], a.double(), atol=1e-6
    )  # a second dtype, its own matrices


def test_encoder_shapes_and_gradients(rig_32x88):
    torch.manual_seed(0)
    for stack in (True, False):
        enc = BEVEncoder(
            rig_32x88,
            GRID,
            in_channels=8,
            out_channels=16,
            heights=HEIGHTS,
            stack_heights=stack,
            mid_channels=8,
        )
        pv = torch.randn(2, 6, 8, 4, 11, requires_grad=True)
        bev = enc(pv, _mask())
        assert bev.shape == (2, 16, *GRID.shape)
        assert (bev >= 0).all()
        bev.mean().backward()
        assert pv.grad[1, 0].abs().sum() == 0 and pv.grad[0, 0].abs().sum() > 0


def test_projected_lift_equals_reduction_of_the_stacked_lift(rig_32x88):
    torch.manual_seed(0)
    enc = BEVEncoder(rig_32x88, GRID, in_channels=8, out_channels=16, heights=HEIGHTS, mid_channels=4)
    pv = torch.randn(2, 6, 8, 4, 11)
    lifted, _ = enc.lift(pv, _mask())
    stacked, _ = SparseLifter(rig_32x88, GRID, HEIGHTS, mode="stack")(
        pv, _mask()
    )  # (B, Z*8, Hb, Wb), z-major
    w = enc.project.weight.reshape(len(HEIGHTS), 4, 8)  # per height: mid x C
    expected = torch.einsum("zmc,bzchw->bmhw", w, stacked.reshape(2, len(HEIGHTS), 8, *GRID.shape))
    assert torch.allclose(lifted, expected, atol=1e-5)


def test_lifter_rejects_wrong_camera_count(rig_32x88):
    with pytest.raises(ValueError, match="6 cameras"):
        SparseLifter(rig_32x88, GRID)(torch.zeros(1, 5, 2, 4, 11))
    with pytest.raises(ValueError, match="mode"):
        SparseLifter(rig_32x88, GRID, mode="max")
