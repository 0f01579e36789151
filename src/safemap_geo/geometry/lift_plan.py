"""The lift plan: the valid samples of a lift arranged by BEV cell, and the lift that reads them.

Only a third of the (camera, cell) pairs of a surround rig are valid and a cell is seen by at most K
(camera, height) pairs (K = 2 for nuScenes at one height), so a :class:`LiftPlan` holds K slots per cell
(:func:`make_lift_plan`); a lift is one batched ``grid_sample`` of the K * Hb * Wb slots from the feature maps
stacked into one image, and a sum over the slots (:func:`lift_with_plan`). The dense sampling grid a plan is
made from and the front ends that cache plans are :mod:`safemap_geo.geometry.lift`.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
import torch.nn.functional as F

__all__ = ["LiftPlan", "lift_with_plan", "make_lift_plan"]


class LiftPlan(NamedTuple):
    """The valid samples of a lift, arranged by cell (see :func:`make_lift_plan`).

    ``K`` is the largest number of (camera, height) samples any cell has; slot ``k`` of cell ``p`` holds its
    ``k``-th sample (cameras in rig order, then heights), or a padding slot that reads zeros.

    Attributes:
        points: (K, P, 2) normalised image coordinates (``align_corners=False``) of each slot, P = Hb * Wb;
            0 for padding.
        camera: (K, P) long, the camera of each slot; ``N`` (no camera) for padding.
        count: (N, P) number of valid heights of each camera at each cell (float).
        valid: (N, Z, Hb, Wb) bool, the dense validity the plan was made from.
    """

    points: torch.Tensor
    camera: torch.Tensor
    count: torch.Tensor
    valid: torch.Tensor


def make_lift_plan(sample_grid: torch.Tensor, valid: torch.Tensor) -> LiftPlan:
    """Arrange a dense sampling grid by cell, keeping only valid samples (differentiable in ``sample_grid``).

    Args:
        sample_grid: (N, Z * Hb, Wb, 2) from :func:`~safemap_geo.geometry.lift.bev_sampling_grid`.
        valid: (N, Z, Hb, Wb) bool.

    Returns:
        :class:`LiftPlan`, in the dtype and device of ``sample_grid``.
    """
    n, z, hb, wb = valid.shape
    p = hb * wb
    pairs = valid.reshape(n * z, p).t()  # (P, N*Z): pair q = camera * Z + height
    per_cell = pairs.sum(dim=1)
    k = max(int(per_cell.max()), 1)
    # a stable sort puts each cell's valid pairs first, in (camera, height) order
    order = torch.argsort((~pairs).to(torch.uint8), dim=1, stable=True)[:, :k].t()  # (K, P)
    used = torch.arange(k, device=valid.device)[:, None] < per_cell[None]
    cell = torch.arange(p, device=valid.device)[None].expand(k, p)
    points = sample_grid.reshape(n * z, p, 2)[order, cell]  # (K, P, 2)
    points = torch.where(used[..., None], points, torch.zeros_like(points))
    camera = torch.where(used, torch.div(order, z, rounding_mode="floor"), torch.full_like(order, n))
    count = valid.reshape(n, z, p).sum(dim=1).to(sample_grid.dtype)
    return LiftPlan(points, camera, count, valid)


def lift_with_plan(
    features: torch.Tensor, plan: LiftPlan, view_mask: torch.Tensor | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """Lift with a :class:`LiftPlan`: one batched ``grid_sample`` and a sum over slots. No input checks.

    The N feature maps are stacked as bands of one ``((N + 1) (h + 2), w + 2)`` image per sample, each band
    with a one-cell replicated rim, plus a last band of zeros: a bilinear read of a valid point (inside
    ``[-0.5, w - 0.5] x [-0.5, h - 0.5]`` of its map) stays in its band and equals border-padded sampling of
    its own map; padding slots read the zero band; a masked view's band is zeroed. One ``grid_sample`` of
    the (K, P) slots then gives (B, C, K, P), summed over K. Differentiable in ``features`` (and
    ``plan.points``).

    Args:
        features: (B, N, C, h, w).
        plan: from :func:`make_lift_plan`.
        view_mask: (B, N) bool, True = available; None = all available.

    Returns:
        ``(bev (B, C, Hb, Wb), coverage (B, Hb, Wb))``, coverage in the features' dtype.
    """
    b, n, c, h, w = features.shape
    _, _, hb, wb = plan.valid.shape
    k, p = plan.camera.shape
    count = plan.count.to(dtype=features.dtype)
    if view_mask is not None:
        m = view_mask.to(features.dtype)
        features = features * m[:, :, None, None, None]
        coverage = m @ count  # (B, P)
    else:
        coverage = count.sum(dim=0, keepdim=True).expand(b, p)
    bands = F.pad(features.reshape(b * n, c, h, w), (1, 1, 1, 1), mode="replicate")
    bands = F.pad(bands.reshape(b, n, c, h + 2, w + 2), (0, 0, 0, 0, 0, 0, 0, 1))  # + the zero band
    bands = bands.transpose(1, 2).reshape(b, c, (n + 1) * (h + 2), w + 2)
    pts = plan.points.to(dtype=features.dtype)
    # feature pixel x = (g + 1) w / 2 - 0.5; in the band image + 1 (rim), + 0.5 for the normalisation
    col = (pts[..., 0] + 1.0) * (w / 2.0) + 1.0
    row = (pts[..., 1] + 1.0) * (h / 2.0) + 1.0 + plan.camera.to(features.dtype) * (h + 2)
    band_grid = torch.stack([col * (2.0 / (w + 2)) - 1.0, row * (2.0 / ((n + 1) * (h + 2))) - 1.0], dim=-1)
    sampled = F.grid_sample(
        bands, band_grid[None].expand(b, k, p, 2), mode="bilinear", padding_mode="border", align_corners=False
    )  # (B, C, K, P)
    bev = sampled.sum(dim=2) / coverage.clamp(min=1.0)[:, None]
    return bev.reshape(b, c, hb, wb), coverage.reshape(b, hb, wb)
