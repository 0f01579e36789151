"""Which feature pixels of a camera look at ground that another camera of the rig also sees.

Conventions as in :mod:`safemap_geo.geometry.rays`: ego frame x forward, y left, z up, the ground the plane
``z = 0``. A feature map of stride ``s`` over an ``H x W`` image has ``h = ceil(H / s)`` rows and
``w = ceil(W / s)`` columns; its cell ``(i, j)`` spans the image evenly, with the centre that
:func:`~safemap_geo.geometry.rays.pixel_rays` gives it (``u = (j + 0.5) * W / w - 0.5``).
"""

from __future__ import annotations

import torch

from safemap_geo.geometry.checks import check_rig_grid
from safemap_geo.geometry.projection import project_points
from safemap_geo.geometry.rays import pixel_rays
from safemap_geo.geometry.rig import CameraRig

__all__ = ["ground_covisibility", "ground_points"]


def _check_size(rig: CameraRig, feature_size: tuple[int, int], stride: int) -> tuple[int, int]:
    try:
        h, w = (int(v) for v in feature_size)
        s = int(stride)
    except (TypeError, ValueError):
        raise ValueError(
            f"ground_covisibility: feature_size must be (h, w) and stride an integer, got {feature_size!r}, "
            f"{stride!r}"
        ) from None
    if s < 1 or h < 1 or w < 1:
        raise ValueError(f"ground_covisibility: need positive sizes, got (h, w) = ({h}, {w}), stride {s}")
    h_img, w_img = rig.image_size
    expected = (-(-h_img // s), -(-w_img // s))
    if (h, w) != expected:
        raise ValueError(
            f"ground_covisibility: a stride-{s} feature map of {h_img} x {w_img} images is {expected[0]} x "
            f"{expected[1]}, got ({h}, {w})"
        )
    return h, w


def ground_points(
    rig: CameraRig, feature_size: tuple[int, int], stride: int, max_range: float = 60.0
) -> tuple[torch.Tensor, torch.Tensor]:
    """Where each feature pixel's ray through its centre meets the ground.

    Args:
        rig: N cameras.
        feature_size: ``(h, w)`` of the feature map, ``ceil`` of the image size over ``stride``.
        stride: the feature map's stride in image pixels.
        max_range: metres; a ground point farther than this from the ego origin (horizontally) is dropped.

    Returns:
        ``(points (N, h, w, 3), hits (N, h, w) bool)``: the ego-frame ground points (z = 0), and whether the
        ray meets the ground in front of the camera within ``max_range`` (False: at or above the horizon,
        or too far; such a point is meaningless).

    Raises:
        ValueError: not a rig, a feature size that does not match the stride, a non-positive range.
    """
    check_rig_grid(rig, owner="ground_points")
    h, w = _check_size(rig, feature_size, stride)
    if not float(max_range) > 0:
        raise ValueError(f"ground_points: max_range must be positive, got {max_range}")
    rays = pixel_rays(rig, h, w)  # (N, h, w, 3)
    centres = rig.centres.to(rays)[:, None, None, :]  # (N, 1, 1, 3)
    dz = rays[..., 2]
    down = dz < -1e-9
    safe_dz = torch.where(down, dz, torch.full_like(dz, -1.0))  # rays that never meet the ground: t unused
    t = -centres[..., 2] / safe_dz  # distance along the ray to z = 0
    points = centres + t[..., None] * rays
    points = torch.cat([points[..., :2], torch.zeros_like(points[..., 2:])], dim=-1)
    hits = down & (t > 0) & (points[..., :2].norm(dim=-1) <= float(max_range))
    return points, hits


def ground_covisibility(
    rig: CameraRig,
    feature_size: tuple[int, int],
    stride: int,
    max_range: float = 60.0,
    min_depth: float = 0.1,
) -> torch.Tensor:
    """For every pair of cameras, the feature pixels of one whose ground point the other sees.

    ``out[m, n, i, j]`` is True when the ray through the centre of cell ``(i, j)`` of camera ``m``'s feature
    map meets the ground in front of ``m`` within ``max_range`` (:func:`ground_points`), and that ground
    point projects inside camera ``n``'s image at a depth above ``min_depth``, for ``n != m``. A camera never
    covers itself (``out[m, m]`` is all False). With a per-sample view mask ``available`` (B, N), the pixels
    some available camera covers are ``(out[None] & available[:, None, :, None, None]).any(2)``.

    Args:
        rig: N cameras (their calibration and image size).
        feature_size: ``(h, w)`` of the feature map, ``ceil`` of the image size over ``stride``.
        stride: the feature map's stride in image pixels.
        max_range: metres from the ego origin (horizontally) beyond which a ground point counts as not seen.
        min_depth: metres; the other camera must see the point at a larger depth.

    Returns:
        (N, N, h, w) bool, on the rig's device.

    Raises:
        ValueError: not a rig, a feature size that does not match the stride, non-positive range or depth.

    Example:
        >>> rig = CameraRig.from_yaws(["A", "B"], [0.0, 60.0], (32, 64), hfov_deg=90.0)
        >>> cov = ground_covisibility(rig, (4, 8), 8)
        >>> cov.shape, bool(cov[0, 0].any()), bool(cov[0, 1, :2].any())
        (torch.Size([2, 2, 4, 8]), False, False)
    """
    if not float(min_depth) > 0:
        raise ValueError(f"ground_covisibility: min_depth must be positive, got {min_depth}")
    points, hits = ground_points(rig, feature_size, stride, max_range)
    n, h, w = hits.shape
    seen = project_points(points.reshape(-1, 3), rig, min_depth=float(min_depth)).valid  # (N_other, N*h*w)
    out = seen.reshape(n, n, h, w).transpose(0, 1) & hits[:, None]  # (m, n, h, w)
    eye = torch.eye(n, dtype=torch.bool, device=out.device)[:, :, None, None]
    return out & ~eye
