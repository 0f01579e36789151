"""Dense auxiliary heads on the perspective-view features (MapTRv2): PV segmentation of the map elements and
depth over bins, plus the depth-weighted lift that reads the depth head. Each exists only when switched on, so
checkpoints of a model without them load unchanged; :class:`DenseHeads` adds them to
:class:`~safemap_geo.models.maptr.MapTRLite`.
"""

from __future__ import annotations

import torch
from torch import nn

from safemap_geo.models.depth import DepthHead
from safemap_geo.models.depth_lift import DepthWeightedLifter

__all__ = ["SEG_BIAS_INIT", "DenseHeads", "make_pv_seg_head"]

#: the initial output bias of the segmentation heads (BEV and PV): sigmoid(-2) = 0.12, as most pixels hold no
#: map element
SEG_BIAS_INIT = -2.0


def make_pv_seg_head(channels: int, num_classes: int) -> nn.Sequential:
    """MapTRv2's PV segmentation head: 3x3 conv + ReLU + 1x1 conv, (M, channels, h, w) -> (M, num_classes, h,
    w) logits; the output bias starts at :data:`SEG_BIAS_INIT`."""
    head = nn.Sequential(
        nn.Conv2d(channels, channels, 3, padding=1),
        nn.ReLU(inplace=True),
        nn.Conv2d(channels, num_classes, 1),
    )
    nn.init.constant_(head[-1].bias, SEG_BIAS_INIT)
    return head


class DenseHeads:
    """The PV segmentation head (``pv_seg_head``), the depth head (``depth_head``) and the depth-weighted
    lifter (``depth_lifter``) of a map model with ``rig``, ``grid`` and ``bev_encoder``; None when off."""

    def build_dense_heads(
        self, pv_channels: int, num_classes: int, pv_seg: bool, depth_bins: int, depth_lift: bool, norm: str
    ) -> None:
        """Build the switched-on heads (after every other module, so the others start as without them)."""
        if isinstance(depth_bins, bool) or int(depth_bins) != depth_bins or int(depth_bins) < 0:
            raise ValueError(f"depth_bins must be an integer >= 0 (0: no depth head), got {depth_bins!r}")
        if depth_lift and not depth_bins:
            raise ValueError("depth_lift needs a depth head: set depth_bins > 0")
        bins = int(depth_bins)
        self.pv_seg_head = make_pv_seg_head(pv_channels, num_classes) if pv_seg else None
        self.depth_head = DepthHead(pv_channels, bins, norm=norm) if bins else None
        lifter = self.bev_encoder.lifter
        self.depth_lifter = (
            DepthWeightedLifter(self.rig, self.grid, bins, lifter.heights, mode=lifter.mode)
            if depth_lift
            else None
        )

    def dense_outputs(self, pv: torch.Tensor, view_mask: torch.Tensor) -> dict:
        """The heads' outputs for pv (B, N, C, h, w) and the (B, N) bool views they are supervised on:
        ``pv_seg`` (B, N, classes, h, w) logits with ``pv_seg_mask`` = ``view_mask``, ``pv_depth``
        (B, N, D, h, w) logits with ``pv_depth_mask`` = ``view_mask``; ``{}`` without heads. A missing view's
        outputs are those of its zero image: the losses leave them out."""
        out = {}
        if self.pv_seg_head is not None:
            b, n = pv.shape[:2]
            logits = self.pv_seg_head(pv.reshape(b * n, *pv.shape[2:]))
            out["pv_seg"] = logits.reshape(b, n, *logits.shape[1:])
            out["pv_seg_mask"] = view_mask
        if self.depth_head is not None:
            out["pv_depth"] = self.depth_head(pv)
            out["pv_depth_mask"] = view_mask
        return out
