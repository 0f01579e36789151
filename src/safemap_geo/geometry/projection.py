"""Projection of ego-frame points into every camera of a rig.

Conventions (see :mod:`safemap_geo.geometry.rig`): ego frame x forward, y left, z up; camera frame OpenCV
(x right, y down, z forward); pixels ``(u, v)`` = (column, row) with the centre of the top-left pixel at
``(0, 0)``, so an image of width ``W`` covers ``u`` in ``[-0.5, W - 0.5)``.

The maths is kornia's: :func:`kornia.geometry.linalg.transform_points` moves points into each camera,
:func:`kornia.geometry.conversions.convert_points_from_homogeneous` divides by depth and ``transform_points``
with ``K`` applies the intrinsics (skew included). Points behind the camera are masked here, because kornia
does not flag them: a point with depth ``<= min_depth`` is invalid and its divisor is clamped to
``min_depth``, so depth 0 never produces NaN or inf and gradients stay finite.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from kornia.geometry.conversions import convert_points_from_homogeneous
from kornia.geometry.linalg import transform_points

from safemap_geo.geometry.checks import check_rig_grid
from safemap_geo.geometry.rig import CameraRig

__all__ = ["Projection", "project_points", "project_camera_points", "inside_image"]


class Projection(NamedTuple):
    """Result of :func:`project_points`.

    Attributes:
        uv: pixel coordinates ``(u, v)``, (N, P, 2) or (B, N, P, 2).
        depth: camera-frame ``z`` in metres (signed: negative behind the camera), (N, P) or (B, N, P).
        valid: bool, in front of the camera (``depth > min_depth``) and inside the image, (N, P) or (B, N, P).
    """

    uv: torch.Tensor
    depth: torch.Tensor
    valid: torch.Tensor


def inside_image(uv: torch.Tensor, image_size: tuple[int, int]) -> torch.Tensor:
    """Whether pixels lie inside an image under the pixel-centre convention.

    Args:
        uv: pixel coordinates (..., 2).
        image_size: ``(H, W)``.

    Returns:
        bool (...,): ``-0.5 <= u < W - 0.5`` and ``-0.5 <= v < H - 0.5``.
    """
    h, w = image_size
    u, v = uv[..., 0], uv[..., 1]
    return (u >= -0.5) & (u < w - 0.5) & (v >= -0.5) & (v < h - 0.5)


def project_camera_points(
    points_cam: torch.Tensor,
    intrinsics: torch.Tensor,
    image_size: tuple[int, int],
    min_depth: float = 1e-3,
) -> Projection:
    """Project camera-frame points with per-camera intrinsics (no extrinsics).

    Args:
        points_cam: camera-frame points (N, P, 3), one set per camera.
        intrinsics: camera matrices (N, 3, 3).
        image_size: ``(H, W)`` of the images the intrinsics belong to.
        min_depth: points with ``z <= min_depth`` are invalid; the divisor is clamped to it.

    Returns:
        :class:`Projection` with ``uv`` (N, P, 2), ``depth`` (N, P), ``valid`` (N, P).
    """
    depth = points_cam[..., 2]
    safe_z = depth.clamp(min=min_depth)
    safe = torch.cat([points_cam[..., :2], safe_z[..., None]], dim=-1)
    xy = convert_points_from_homogeneous(safe)  # (N, P, 2) on the plane z = 1
    uv = transform_points(intrinsics, xy)  # K applied to (x, y, 1), skew included
    valid = (depth > min_depth) & inside_image(uv, image_size)
    return Projection(uv, depth, valid)


def _check_points(points: torch.Tensor, name: str) -> None:
    if not isinstance(points, torch.Tensor):
        raise ValueError(f"{name} must be a torch.Tensor, got {type(points).__name__}")
    if points.ndim not in (2, 3) or points.shape[-1] != 3:
        raise ValueError(f"{name} must have shape (P, 3) or (B, P, 3), got {tuple(points.shape)}")
    if not points.is_floating_point():
        raise ValueError(f"{name} must be a floating-point tensor, got {points.dtype}")
    if not torch.isfinite(points).all():
        raise ValueError(f"{name} contains NaN or inf")


def project_points(points_ego: torch.Tensor, rig: CameraRig, min_depth: float = 1e-3) -> Projection:
    """Project ego-frame points into every camera of ``rig``.

    Differentiable in the points and in the rig's calibration (``intrinsics``, ``ego_T_cam``). The rig is
    cast to the points' device and dtype.

    Args:
        points_ego: ego-frame points (P, 3), or a batch (B, P, 3), metres.
        rig: the cameras (N of them).
        min_depth: metres; points at camera depth ``<= min_depth`` are invalid (behind or on the camera
            plane).

    Returns:
        :class:`Projection` ``(uv, depth, valid)``: (N, P, 2), (N, P), (N, P) for (P, 3) points, and
        (B, N, P, 2), (B, N, P), (B, N, P) for (B, P, 3) points. ``valid`` = in front and inside the image.

    Example:
        >>> rig = CameraRig.nuscenes()
        >>> proj = project_points(torch.tensor([[10.0, 0.0, 0.0]]), rig)
        >>> proj.uv.shape, bool(proj.valid[0, 0])
        (torch.Size([6, 1, 2]), True)
    """
    check_rig_grid(rig)
    _check_points(points_ego, "points_ego")
    n = len(rig)
    batched = points_ego.ndim == 3
    pts = points_ego if batched else points_ego[None]
    b, p, _ = pts.shape
    cam_T_ego = rig.cam_T_ego.to(device=pts.device, dtype=pts.dtype)
    K = rig.intrinsics.to(device=pts.device, dtype=pts.dtype)
    flat = pts.reshape(1, b * p, 3).expand(n, b * p, 3)
    points_cam = transform_points(cam_T_ego, flat)  # (N, B*P, 3)
    uv, depth, valid = project_camera_points(points_cam, K, rig.image_size, min_depth)
    uv = uv.reshape(n, b, p, 2).transpose(0, 1)
    depth = depth.reshape(n, b, p).transpose(0, 1)
    valid = valid.reshape(n, b, p).transpose(0, 1)
    if not batched:
        uv, depth, valid = uv[0], depth[0], valid[0]
    return Projection(uv, depth, valid)
