"""Viewing rays of a rig and the reverse map from ego-frame directions to camera pixels.

Conventions: ego frame x forward, y left, z up; azimuth in degrees in (-180, 180], counter-clockwise from
ego +x (+90 = left); elevation in degrees, positive up. Rays and directions are *directions* (at infinity):
only the rotation of ``ego_T_cam`` acts on them, the camera centre does not.
"""

from __future__ import annotations

import operator
from collections.abc import Sequence
from typing import NamedTuple

import torch
from kornia.geometry import create_meshgrid
from kornia.geometry.linalg import transform_points

from safemap_geo.geometry.checks import check_rig_grid
from safemap_geo.geometry.projection import project_camera_points
from safemap_geo.geometry.rig import CameraRig

__all__ = ["CameraHit", "pixel_rays", "ray_angles", "angles_to_directions", "directions_to_pixels"]


class CameraHit(NamedTuple):
    """Result of :func:`directions_to_pixels`.

    Attributes:
        camera: (M,) long, index into the rig's ``names`` of the chosen camera.
        uv: (M, 2) pixel ``(u, v)`` in that camera (clamped to the image when not visible).
        visible: (M,) bool, whether the chosen camera actually sees the direction.
    """

    camera: torch.Tensor
    uv: torch.Tensor
    visible: torch.Tensor


def _rotations(rig: CameraRig, like: torch.Tensor) -> torch.Tensor:
    return rig.ego_T_cam[:, :3, :3].to(device=like.device, dtype=like.dtype)


def pixel_rays(
    rig: CameraRig,
    H: int | None = None,
    W: int | None = None,
    device: torch.device | str | None = None,
    dtype: torch.dtype | None = None,
) -> torch.Tensor:
    """Unit viewing rays in the ego frame through the cell centres of an ``H x W`` grid over each image.

    The grid spans the whole image: cell ``(i, j)`` has its centre at pixel
    ``u = (j + 0.5) * W_img / W - 0.5``, ``v = (i + 0.5) * H_img / H - 0.5``; for a feature map of stride
    ``s`` with ``W_img = s * W`` that is ``u = (j + 0.5) * s - 0.5``. With ``H, W`` left out, the image size.

    Args:
        rig: N cameras.
        H, W: grid size (rows, columns).
        device, dtype: of the result (default: the rig's).

    Returns:
        (N, H, W, 3) unit directions in the ego frame.
    """
    check_rig_grid(rig)
    h_img, w_img = rig.image_size
    h = h_img if H is None else int(H)
    w = w_img if W is None else int(W)
    if h <= 0 or w <= 0:
        raise ValueError(f"pixel_rays: grid size must be positive, got (H, W) = ({h}, {w})")
    device = rig.intrinsics.device if device is None else device
    dtype = rig.intrinsics.dtype if dtype is None else dtype
    n = len(rig)
    ji = create_meshgrid(
        h, w, normalized_coordinates=False, device=device, dtype=dtype
    )  # (1, h, w, 2) = (j, i)
    scale = torch.tensor([w_img / w, h_img / h], device=device, dtype=dtype)
    uv = ((ji + 0.5) * scale - 0.5).reshape(1, h * w, 2).expand(n, h * w, 2)
    K_inv = torch.linalg.inv(rig.intrinsics.to(device=device, dtype=dtype))
    xy = transform_points(K_inv, uv)  # (N, h*w, 2) on the plane z = 1
    d_cam = torch.cat([xy, torch.ones_like(xy[..., :1])], dim=-1)
    d_cam = d_cam / d_cam.norm(dim=-1, keepdim=True)
    d_ego = torch.einsum("nij,npj->npi", _rotations(rig, d_cam), d_cam)
    return d_ego.reshape(n, h, w, 3)


def ray_angles(rays: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Azimuth and elevation of ego-frame directions.

    Args:
        rays: (..., 3) directions (need not be unit).

    Returns:
        ``(azimuth_deg (...), elevation_deg (...))``: azimuth in (-180, 180] counter-clockwise from +x,
        elevation in [-90, 90], positive up.
    """
    if not isinstance(rays, torch.Tensor) or rays.ndim < 1 or rays.shape[-1] != 3:
        shape = tuple(rays.shape) if isinstance(rays, torch.Tensor) else type(rays).__name__
        raise ValueError(f"ray_angles: rays must have shape (..., 3), got {shape}")
    x, y, z = rays.unbind(-1)
    az = torch.rad2deg(torch.atan2(y, x))
    az = torch.where(az <= -180.0, az + 360.0, az)
    el = torch.rad2deg(torch.atan2(z, torch.hypot(x, y)))
    return az, el


def angles_to_directions(azimuth_deg: torch.Tensor, elevation_deg: torch.Tensor) -> torch.Tensor:
    """Unit ego-frame directions (..., 3) from azimuth and elevation (..., ) in degrees; inverse of
    :func:`ray_angles`."""
    az, el = torch.deg2rad(azimuth_deg), torch.deg2rad(elevation_deg)
    return torch.stack([torch.cos(el) * torch.cos(az), torch.cos(el) * torch.sin(az), torch.sin(el)], dim=-1)


def _camera_mask(
    rig: CameraRig, cameras: Sequence[str] | Sequence[int] | torch.Tensor | None
) -> torch.Tensor:
    n = len(rig)
    if cameras is None:
        return torch.ones(n, dtype=torch.bool)
    if isinstance(cameras, torch.Tensor) and cameras.dtype == torch.bool:
        if cameras.shape != (n,):
            raise ValueError(
                f"directions_to_pixels: a bool camera mask must have shape ({n},), got {tuple(cameras.shape)}"
            )
        mask = cameras.detach().cpu().clone()
    else:
        items = cameras.tolist() if isinstance(cameras, torch.Tensor) else list(cameras)
        mask = torch.zeros(n, dtype=torch.bool)
        for c in items:
            if isinstance(c, str):
                mask[rig.index(c)] = True
                continue
            try:
                i = operator.index(c)  # int, numpy integer, 0-d integer tensor
            except TypeError:
                i = None
            if i is None or isinstance(c, bool) or not -n <= i < n:
                raise ValueError(
                    f"directions_to_pixels: unknown camera {c!r}; this rig has {list(rig.names)}"
                )
            mask[i] = True
    if not mask.any():
        raise ValueError("directions_to_pixels: cameras selects no camera")
    return mask


def directions_to_pixels(
    directions: torch.Tensor,
    rig: CameraRig,
    cameras: Sequence[str] | Sequence[int] | torch.Tensor | None = None,
) -> CameraHit:
    """Which camera sees each ego-frame direction (a point at infinity), and at which pixel.

    Rule, vectorised over the M directions:

    1. each direction is rotated into every allowed camera; a camera sees it when the camera-frame ``z`` is
       positive and its projection lies inside the image;
    2. among the cameras that see it, the one whose optical axis is closest in angle wins;
    3. when none sees it, every allowed camera projects it with ``z`` forced to at least 1e-6 (so a direction
       behind a camera lands far outside the image on the side it points to), the pixel is clamped to the
       image's pixel centres ``[0, W - 1] x [0, H - 1]``, and the camera whose clamped pixel's ray is closest
       in angle to the direction wins (the nearest image); ``visible`` is then False.

    Ties go to the lower camera index. Not differentiable in the choice of camera (it is discrete).

    Args:
        directions: (M, 3) ego-frame directions (any non-zero length).
        rig: N cameras.
        cameras: the allowed cameras: names, indices or a bool mask (N,); default all.

    Returns:
        :class:`CameraHit` ``(camera (M,) long index into rig.names, uv (M, 2), visible (M,) bool)``.
    """
    check_rig_grid(rig)
    if not isinstance(directions, torch.Tensor) or directions.ndim != 2 or directions.shape[-1] != 3:
        shape = tuple(directions.shape) if isinstance(directions, torch.Tensor) else type(directions).__name__
        raise ValueError(f"directions_to_pixels: directions must have shape (M, 3), got {shape}")
    if not directions.is_floating_point():
        directions = directions.to(rig.intrinsics.dtype)
    if not torch.isfinite(directions).all():
        raise ValueError("directions_to_pixels: directions contain NaN or inf")
    norm = directions.norm(dim=-1, keepdim=True)
    if (norm == 0).any():
        raise ValueError("directions_to_pixels: directions contain a zero vector")
    allowed = _camera_mask(rig, cameras).to(directions.device)
    d = directions / norm
    m = d.shape[0]
    h_img, w_img = rig.image_size
    K = rig.intrinsics.to(device=d.device, dtype=d.dtype)
    # R^T d for every camera: (N, M, 3)
    d_cam = torch.einsum("nji,mj->nmi", _rotations(rig, d), d)
    uv, depth, inside = project_camera_points(d_cam, K, rig.image_size, min_depth=1e-6)
    sees = inside & allowed[:, None]
    neg_inf = torch.finfo(d.dtype).min
    best_seen = torch.where(sees, depth, torch.full_like(depth, neg_inf)).argmax(dim=0)  # cos to the axis = z
    # nearest image for the unseen
    lo = uv.new_tensor([0.0, 0.0])
    hi = uv.new_tensor([w_img - 1.0, h_img - 1.0])
    uv_c = torch.maximum(torch.minimum(uv, hi), lo)
    xy = transform_points(torch.linalg.inv(K), uv_c)
    ray_c = torch.cat([xy, torch.ones_like(xy[..., :1])], dim=-1)
    ray_c = ray_c / ray_c.norm(dim=-1, keepdim=True)
    cos_c = (ray_c * d_cam).sum(-1)
    best_near = torch.where(allowed[:, None], cos_c, torch.full_like(cos_c, neg_inf)).argmax(dim=0)
    visible = sees.any(dim=0)
    camera = torch.where(visible, best_seen, best_near)
    idx = torch.arange(m, device=d.device)
    uv_out = torch.where(visible[:, None], uv[camera, idx], uv_c[camera, idx])
    return CameraHit(camera.long(), uv_out, visible)
