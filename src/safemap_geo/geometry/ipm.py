"""Inverse perspective mapping: camera images resampled onto the ground plane (ego z = 0) BEV raster.

``ground_homography`` maps homogeneous BEV cell coordinates ``(col, row, 1)`` to image pixels
``(u, v, 1)`` for points on the plane z = 0:

    H = K @ [r1 r2 t] @ A,   A: (col, row, 1) -> (x, y, 1) the affine map of the grid,

with ``[r1 r2 t]`` the first two rotation columns and the translation of ``cam_T_ego``. ``ipm_warp`` hands
``H^-1`` (image -> BEV, kornia's source -> destination convention) to
:func:`kornia.geometry.transform.warp_perspective`, which samples each BEV cell at ``H (col, row, 1)``.
The homography also maps ground points *behind* a camera into the image (mirrored), so the warp is masked
with the validity of the projected cell centres.
"""

from __future__ import annotations

import torch
from kornia.geometry.transform import warp_perspective

from safemap_geo.geometry.bev_grid import BevGrid
from safemap_geo.geometry.checks import check_rig_grid
from safemap_geo.geometry.projection import project_points
from safemap_geo.geometry.rig import CameraRig

__all__ = ["ground_homography", "ground_validity", "ipm_warp"]


def _cell_to_ego(grid: BevGrid, like: torch.Tensor) -> torch.Tensor:
    """Affine (3, 3) mapping homogeneous cell ``(col, row, 1)`` to ego ``(x, y, 1)``."""
    dx, dy = grid.cell_size
    x_max, y_max = grid.x_range[1], grid.y_range[1]
    return like.new_tensor([[0.0, -dx, x_max - 0.5 * dx], [-dy, 0.0, y_max - 0.5 * dy], [0.0, 0.0, 1.0]])


def ground_homography(rig: CameraRig, grid: BevGrid) -> torch.Tensor:
    """Homographies (N, 3, 3) from BEV cell ``(col, row, 1)`` to image pixel ``(u, v, 1)`` for the plane
    z = 0.

    Differentiable in the calibration; in the rig's dtype and device.

    Args:
        rig: N cameras.
        grid: BEV raster.

    Returns:
        (N, 3, 3), defined up to scale (the third row gives the camera depth of the ground point).
    """
    check_rig_grid(rig, grid)
    cam_T_ego = rig.cam_T_ego
    plane = torch.cat([cam_T_ego[:, :3, 0:2], cam_T_ego[:, :3, 3:4]], dim=-1)  # [r1 r2 t] (N, 3, 3)
    return rig.intrinsics @ plane @ _cell_to_ego(grid, cam_T_ego)


def ground_validity(rig: CameraRig, grid: BevGrid, min_depth: float = 1e-3) -> torch.Tensor:
    """Which ground cell centres (z = 0) each camera sees: (N, Hb, Wb) bool (in front and inside the
    image)."""
    hb, wb = grid.shape
    centres = grid.cell_centres(device=rig.intrinsics.device, dtype=rig.intrinsics.dtype).reshape(-1, 2)
    pts = torch.cat([centres, torch.zeros_like(centres[:, :1])], dim=-1)
    return project_points(pts, rig, min_depth=min_depth).valid.reshape(len(rig), hb, wb)


def ipm_warp(
    images: torch.Tensor,
    rig: CameraRig,
    grid: BevGrid,
    mode: str = "bilinear",
    min_depth: float = 1e-3,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Warp every camera image onto the ground-plane BEV raster.

    Equal, to interpolation tolerance, to bilinearly sampling each image at the projection of each ground
    cell centre. Images of another size than ``rig.image_size`` are treated with ``rig.resized(H, W)``.
    Differentiable in the images.

    Args:
        images: (B, N, C, H, W), camera order of ``rig.names``.
        rig: N cameras.
        grid: BEV raster (Hb, Wb).
        mode: ``'bilinear'`` or ``'nearest'``.
        min_depth: metres, ground points nearer a camera plane (or behind it) are invalid.

    Returns:
        ``(bev (B, N, C, Hb, Wb), valid (N, Hb, Wb) bool)``; ``bev`` is 0 where not valid.
    """
    if not isinstance(images, torch.Tensor) or images.ndim != 5:
        shape = tuple(images.shape) if isinstance(images, torch.Tensor) else type(images).__name__
        raise ValueError(f"ipm_warp: images must have shape (B, N, C, H, W), got {shape}")
    check_rig_grid(rig)
    b, n, c, h, w = images.shape
    if n != len(rig):
        raise ValueError(f"ipm_warp: images have {n} views but the rig has {len(rig)} cameras")
    if not images.is_floating_point():
        raise ValueError(f"ipm_warp: images must be floating point, got {images.dtype}")
    if (h, w) != rig.image_size:
        rig = rig.resized(h, w)
    hb, wb = grid.shape
    H = ground_homography(rig, grid).to(device=images.device, dtype=images.dtype)
    M = torch.linalg.inv(H)  # image pixel -> BEV cell: kornia's source -> destination
    M = M[None].expand(b, n, 3, 3).reshape(b * n, 3, 3)
    bev = warp_perspective(
        images.reshape(b * n, c, h, w), M, (hb, wb), mode=mode, padding_mode="zeros", align_corners=True
    ).reshape(b, n, c, hb, wb)
    valid = ground_validity(rig, grid, min_depth=min_depth).to(images.device)
    return bev * valid[None, :, None].to(bev.dtype), valid
