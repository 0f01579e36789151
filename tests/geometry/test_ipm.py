"""Tests of safemap_geo.geometry.ipm."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from safemap_geo.geometry import (
    BevGrid,
    CameraRig,
    ground_homography,
    ground_validity,
    ipm_warp,
    project_points,
)


def _ground_centres(grid: BevGrid) -> torch.Tensor:
    c = grid.cell_centres(dtype=torch.float64).reshape(-1, 2)
    return torch.cat([c, torch.zeros_like(c[:, :1])], dim=-1)


def test_homography_equals_point_projection():
    rig = CameraRig.nuscenes((90, 160))
    grid = BevGrid((-30, 30), (-15, 15), 1.5)
    hb, wb = grid.shape
    H = ground_homography(rig, grid)
    assert H.shape == (6, 3, 3)
    rows, cols = torch.meshgrid(torch.arange(hb), torch.arange(wb), indexing="ij")
    colrow1 = torch.stack([cols, rows, torch.ones_like(rows)], dim=-1).reshape(-1, 3).double()
    uvw = torch.einsum("nij,pj->npi", H, colrow1)
    proj = project_points(_ground_centres(grid), rig)
    assert torch.allclose(uvw[..., 2], proj.depth, atol=1e-9)  # third row = camera depth
    uv = uvw[..., :2] / uvw[..., 2:]
    front = proj.depth > 0.5
    assert torch.allclose(uv[front], proj.uv[front], atol=1e-6)
    assert torch.equal(ground_validity(rig, grid).reshape(6, -1), proj.valid)


def test_ipm_warp_equals_sampling_at_projected_centres():
    rig = CameraRig.nuscenes((48, 88))
    grid = BevGrid((-30, 30), (-15, 15), 1.2)
    g = torch.Generator().manual_seed(0)
    images = F.avg_pool2d(torch.rand(6, 3, 48, 88, generator=g, dtype=torch.float64), 3, 1, 1).reshape(
        1, 6, 3, 48, 88
    )
    bev, valid = ipm_warp(images, rig, grid)
    hb, wb = grid.shape
    assert bev.shape == (1, 6, 3, hb, wb) and valid.shape == (6, hb, wb) and valid.dtype == torch.bool
    proj = project_points(_ground_centres(grid), rig)
    gs = (proj.uv + 0.5) / torch.tensor([88.0, 48.0], dtype=torch.float64) * 2 - 1
    ref = F.grid_sample(images[0], gs[:, None], align_corners=False).reshape(6, 3, hb, wb)
    ref = ref * proj.valid.reshape(6, 1, hb, wb)
    assert valid.sum() > 100
    assert torch.allclose(bev[0], ref, atol=1e-6)
    # the mirrored ground behind each camera is masked
    behind = (proj.depth <= 0).reshape(6, hb, wb)
    assert behind.any() and (bev[0].abs().sum(1)[behind] == 0).all()


def test_ipm_warp_other_image_size_uses_resized_rig():
    rig = CameraRig.nuscenes()  # 900 x 1600
    grid = BevGrid(resolution=3.0)
    images = torch.rand(2, 6, 1, 45, 80, generator=torch.Generator().manual_seed(1))
    bev, valid = ipm_warp(images, rig, grid)
    bev_r, valid_r = ipm_warp(images, rig.resized(45, 80), grid)
    assert torch.equal(valid, valid_r) and valid.any()
    assert torch.allclose(bev, bev_r)


def test_ipm_warp_validation():
    rig = CameraRig.nuscenes((48, 88))
    with pytest.raises(ValueError, match=r"images must have shape \(B, N, C, H, W\)"):
        ipm_warp(torch.zeros(6, 3, 48, 88), rig, BevGrid())
    with pytest.raises(ValueError, match="images have 5 views but the rig has 6 cameras"):
        ipm_warp(torch.zeros(1, 5, 3, 48, 88), rig, BevGrid())
    with pytest.raises(ValueError, match="grid must be a BevGrid"):
        ground_homography(rig, (100, 50))
