"""Depth supervision of the perspective-view features (MapTRv2 / BEVDepth): depth bins, a small depth head
and its classification loss.

Bins: ``D`` uniform bins over :data:`DEPTH_RANGE` (1 to 61 m of camera-frame depth; ``D = 60`` gives 1 m
bins). The map window of the configs (60 x 30 m) lies within 34 m of every camera, so the range covers every
pillar point the lift reads with room for the occluders behind it. A target pixel is valid when its depth
lies in the range; 0 (no depth: sky, or no LiDAR return) and depths outside are ignored.

Targets come at a data stride (SynthRoad: 8 pixels, the minimum depth per patch) and are pooled to the
feature size here by the same rule (:func:`pool_depth_target`).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from safemap_geo.models.backbone import ConvNormAct

__all__ = ["DEPTH_RANGE", "DepthHead", "depth_bin_index", "depth_loss", "pool_depth_target"]

#: (min, max) camera-frame depth in metres covered by the depth bins
DEPTH_RANGE: tuple[float, float] = (1.0, 61.0)


def _check_bins(bins: int) -> int:
    if isinstance(bins, bool) or int(bins) != bins or int(bins) < 1:
        raise ValueError(f"depth bins must be an integer >= 1, got {bins!r}")
    return int(bins)


def depth_bin_index(depth: torch.Tensor, bins: int, clamp: bool = False) -> torch.Tensor:
    """The bin (long, same shape as ``depth`` metres) of each depth among ``bins`` uniform bins over
    :data:`DEPTH_RANGE`; -1 outside the range, or with ``clamp`` the nearest end bin instead."""
    d = _check_bins(bins)
    lo, hi = DEPTH_RANGE
    idx = torch.floor((depth.float() - lo) * (d / (hi - lo))).long()
    if clamp:
        return idx.clamp(0, d - 1)
    return torch.where((idx >= 0) & (idx < d), idx, torch.full_like(idx, -1))


def pool_depth_target(depth: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """Depth targets (B, N, Hd, Wd) (0: none) pooled to ``size`` = (h, w) by the minimum valid depth per
    patch: (B, N, h, w) float32; ``Hd`` and ``Wd`` must be the same integer multiple of ``h`` and ``w``."""
    if depth.ndim != 4:
        raise ValueError(f"depth targets must be (B, N, Hd, Wd), got {tuple(depth.shape)}")
    (hd, wd), (h, w) = depth.shape[-2:], size
    if hd % h or wd % w or hd // h != wd // w:
        raise ValueError(
            f"depth targets of {hd} x {wd} cannot be pooled to the features' {h} x {w} (need one integer "
            "factor on both sides)"
        )
    d = depth.float()
    k = hd // h
    if k == 1:
        return d
    b, n = d.shape[:2]
    far = torch.where(d > 0, d, torch.full_like(d, float("inf"))).reshape(b * n, 1, hd, wd)
    low = -F.max_pool2d(-far, k)
    return torch.where(torch.isfinite(low), low, torch.zeros_like(low)).reshape(b, n, h, w)


def depth_loss(
    logits: torch.Tensor, depth: torch.Tensor, view_mask: torch.Tensor | None = None
) -> torch.Tensor:
    """Cross-entropy of depth-bin logits over the pixels with a valid target in the available views.

    Args:
        logits: (B, N, D, h, w).
        depth: (B, N, Hd, Wd) metres (0: none), pooled to (h, w) (:func:`pool_depth_target`).
        view_mask: (B, N) bool, the views to supervise (None: all).

    Returns:
        the mean over the supervised pixels (0, with gradient, when there is none).
    """
    if logits.ndim != 5:
        raise ValueError(f"depth logits must be (B, N, D, h, w), got {tuple(logits.shape)}")
    b, n, d, h, w = logits.shape
    if depth.ndim != 4 or tuple(depth.shape[:2]) != (b, n):
        raise ValueError(
            f"depth targets must be ({b}, {n}, Hd, Wd) for logits {tuple(logits.shape)}, got "
            f"{tuple(depth.shape)}"
        )
    target = depth_bin_index(pool_depth_target(depth.to(logits.device), (h, w)), d)
    if view_mask is not None:
        if tuple(view_mask.shape) != (b, n):
            raise ValueError(f"view_mask must be ({b}, {n}), got {tuple(view_mask.shape)}")
        target = torch.where(
            view_mask.to(target.device)[:, :, None, None], target, torch.full_like(target, -1)
        )
    flat = logits.permute(0, 1, 3, 4, 2).reshape(-1, d)
    target = target.reshape(-1)
    valid = target >= 0
    if not bool(valid.any()):
        return logits.sum() * 0.0
    return F.cross_entropy(flat[valid].float(), target[valid])


class DepthHead(nn.Module):
    """Depth-bin logits of perspective-view features: 3x3 conv + norm + ReLU, then a 1x1 conv to ``bins``.

    ``forward(pv (B, N, C, h, w)) -> logits (B, N, bins, h, w)``.
    """

    def __init__(
        self, in_channels: int, bins: int, mid_channels: int | None = None, norm: str = "bn"
    ) -> None:
        super().__init__()
        self.bins = _check_bins(bins)
        mid = int(mid_channels or in_channels)
        self.body = ConvNormAct(in_channels, mid, 3, 1, norm)
        self.out = nn.Conv2d(mid, self.bins, 1)

    def forward(self, pv: torch.Tensor) -> torch.Tensor:
        if pv.ndim != 5:
            raise ValueError(f"DepthHead: pv must be (B, N, C, h, w), got {tuple(pv.shape)}")
        b, n, c, h, w = pv.shape
        x = self.out(self.body(pv.reshape(b * n, c, h, w)))
        return x.reshape(b, n, self.bins, h, w)

    def extra_repr(self) -> str:
        lo, hi = DEPTH_RANGE
        return f"bins={self.bins}, range=({lo:g}, {hi:g}) m"
