"""MapTR's set-prediction losses: focal classification, ordered point L1, edge-direction cosine, on every
layer.

Normalisation follows MapTR (mmdet ``avg_factor``): every term is summed over its elements (queries x
classes, matched points x coordinates, matched edges) and divided by the number of GT instances in the batch
(at least 1). Point L1 is on coordinates normalised to the window; edge directions are compared in metres.
Optional MapTRv2-style auxiliary BEV segmentation: BCE (``pos_weight`` 4) of ``bev_seg`` logits against
``targets[b]["seg"]`` masks; perspective-view segmentation: BCE (``pos_weight`` 1, MapTRv2's) of the
``pv_seg`` logits (B, N, C, h, w) against ``targets[b]["pv_seg"]`` (N, C, h, w), averaged over the views
that ``pv_seg_mask`` (B, N) marks available (a missing view has nothing to segment); and depth:
cross-entropy of the ``pv_depth`` bin logits against ``targets[b]["depth"]``
(:func:`~safemap_geo.models.depth.depth_loss`); without depth targets that term is off and one log line
says so.
"""

from __future__ import annotations

import logging

import torch
import torch.nn.functional as F
from torch import nn

from safemap_geo.geometry import BevGrid
from safemap_geo.models.depth import depth_loss
from safemap_geo.models.matcher import HungarianMatcher
from safemap_geo.models.one_to_many import repeat_targets

log = logging.getLogger(__name__)

__all__ = ["MapCriterion", "sigmoid_focal_loss"]


def sigmoid_focal_loss(
    logits: torch.Tensor, targets: torch.Tensor, alpha: float = 0.25, gamma: float = 2.0
) -> torch.Tensor:
    """Element-wise sigmoid focal loss (RetinaNet), same shape as ``logits``; ``targets`` in {0, 1}."""
    prob = logits.sigmoid()
    ce = F.binary_cross_entropy_with_logits(logits, targets, reduction="none")
    p_t = prob * targets + (1 - prob) * (1 - targets)
    loss = ce * (1 - p_t).pow(gamma)
    if alpha >= 0:
        loss = loss * (alpha * targets + (1 - alpha) * (1 - targets))
    return loss


class MapCriterion(nn.Module):
    """Matching + weighted losses for the model's output dict (docs/ARCHITECTURE.md).

    ``forward(outputs, targets) -> dict`` of **already weighted** scalar tensors: ``loss_cls``, ``loss_pts``,
    ``loss_dir`` for the last layer, ``d{i}.loss_cls`` ... for ``outputs["aux_outputs"][i]``, ``loss_seg``
    when ``weight_seg > 0``, ``loss_pv_seg`` when ``weight_pv_seg > 0``, ``loss_depth`` when
    ``weight_depth > 0`` and the targets have depth, every entry of ``outputs["aux_losses"]`` (already
    weighted by the model), the one-to-many group's terms ``o2m.loss_cls`` ... (last layer) and
    ``o2m.d{i}.loss_cls`` ... when the outputs have ``one2many`` (each GT repeated ``k`` times, times
    ``weight``; normalised by the repeated GT count), and ``loss`` = the sum of all of them. ``targets`` are
    the dicts of :func:`build_targets` (with ``pv_seg`` masks (N, C, h, w) when ``weight_pv_seg > 0``).

    Args:
        num_classes: C.
        weight_cls, weight_pts, weight_dir, weight_seg: loss weights (MapTR: 2, 5, 0.005; seg off).
        alpha, gamma: focal loss parameters (used by the matcher too).
        matcher: default ``HungarianMatcher(cost_class=2, cost_pts=5, alpha, gamma)``.
        grid: the map window, to compare edge directions in metres (default ``BevGrid()``).
        seg_pos_weight: BCE positive weight of the segmentation loss.
        weight_pv_seg: weight of the perspective-view segmentation loss (MapTRv2: 2; 0 = off).
        pv_seg_pos_weight: its BCE positive weight (MapTRv2: 1).
        weight_depth: weight of the depth loss (MapTRv2: 3; 0: off).
    """

    def __init__(
        self,
        num_classes: int = 3,
        weight_cls: float = 2.0,
        weight_pts: float = 5.0,
        weight_dir: float = 0.005,
        weight_seg: float = 0.0,
        alpha: float = 0.25,
        gamma: float = 2.0,
        matcher: HungarianMatcher | None = None,
        grid: BevGrid | None = None,
        seg_pos_weight: float = 4.0,
        weight_pv_seg: float = 0.0,
        pv_seg_pos_weight: float = 1.0,
        weight_depth: float = 0.0,
    ) -> None:
        super().__init__()
        self.num_classes = num_classes
        self.weight_cls, self.weight_pts, self.weight_dir, self.weight_seg = (
            weight_cls,
            weight_pts,
            weight_dir,
            weight_seg,
        )
        self.alpha, self.gamma = alpha, gamma
        self.matcher = matcher or HungarianMatcher(cost_class=2.0, cost_pts=5.0, alpha=alpha, gamma=gamma)
        self.grid = grid or BevGrid()
        self.seg_pos_weight = seg_pos_weight
        self.weight_pv_seg, self.pv_seg_pos_weight = float(weight_pv_seg), float(pv_seg_pos_weight)
        if not weight_depth >= 0:
            raise ValueError(f"MapCriterion: weight_depth must be >= 0, got {weight_depth}")
        self.weight_depth = float(weight_depth)
        self._said_no_depth = False

    def layer_losses(
        self,
        pred_logits: torch.Tensor,
        pred_points: torch.Tensor,
        targets: list[dict[str, torch.Tensor]],
        num_gt: float,
    ) -> dict[str, torch.Tensor]:
        """Weighted ``loss_cls``, ``loss_pts``, ``loss_dir`` of one decoder layer.

        Args:
            pred_logits: (B, Q, C). pred_points: (B, Q, P, 2) normalised. targets: B dicts. num_gt:
                normaliser.
        """
        indices = self.matcher(pred_logits, pred_points, targets)
        b_idx = torch.cat([torch.full_like(q, b) for b, (q, _, _) in enumerate(indices)])
        q_idx = torch.cat([q for q, _, _ in indices])
        tgt_labels = torch.cat([t["labels"][g] for t, (_, g, _) in zip(targets, indices)])
        tgt_points = torch.cat([t["perms"][g, s] for t, (_, g, s) in zip(targets, indices)]).to(
            pred_points.dtype
        )

        onehot = torch.zeros_like(pred_logits)
        onehot[b_idx, q_idx, tgt_labels] = 1.0
        loss_cls = sigmoid_focal_loss(pred_logits, onehot, self.alpha, self.gamma).sum() / num_gt

        matched = pred_points[b_idx, q_idx]  # (M, P, 2)
        loss_pts = (matched - tgt_points).abs().sum() / num_gt
        pred_m, tgt_m = self.grid.normalized_to_metric(matched), self.grid.normalized_to_metric(tgt_points)
        pred_dir, tgt_dir = pred_m[:, 1:] - pred_m[:, :-1], tgt_m[:, 1:] - tgt_m[:, :-1]
        cos = F.cosine_similarity(pred_dir, tgt_dir, dim=-1, eps=1e-6)
        loss_dir = (1.0 - cos).sum() / num_gt
        return {
            "loss_cls": self.weight_cls * loss_cls,
            "loss_pts": self.weight_pts * loss_pts,
            "loss_dir": self.weight_dir * loss_dir,
        }

    def forward(self, outputs: dict, targets: list[dict[str, torch.Tensor]]) -> dict[str, torch.Tensor]:
        """Args: outputs: the model's dict (``pred_logits``, ``pred_points``, ``aux_outputs``, ...); targets:
        B dicts."""
        if len(targets) != outputs["pred_logits"].shape[0]:
            raise ValueError(
                f"MapCriterion: {len(targets)} targets for a batch of {outputs['pred_logits'].shape[0]}"
            )
        num_gt = max(float(sum(t["labels"].numel() for t in targets)), 1.0)
        losses = self.layer_losses(outputs["pred_logits"], outputs["pred_points"], targets, num_gt)
        for i, aux in enumerate(outputs.get("aux_outputs", [])):
            for key, value in self.layer_losses(
                aux["pred_logits"], aux["pred_points"], targets, num_gt
            ).items():
                losses[f"d{i}.{key}"] = value
        if self.weight_seg > 0:
            if outputs.get("bev_seg") is None:
                raise ValueError(
                    "MapCriterion: weight_seg > 0 but the model gives no 'bev_seg' (build it with "
                    "bev_seg=True)"
                )
            seg_logits = outputs["bev_seg"]
            seg_target = torch.stack([t["seg"] for t in targets]).to(seg_logits)
            if seg_target.shape != seg_logits.shape:
                raise ValueError(
                    f"MapCriterion: seg targets {tuple(seg_target.shape)} do not match bev_seg "
                    f"{tuple(seg_logits.shape)}"
                )
            pos_weight = seg_logits.new_tensor(self.seg_pos_weight)
            losses["loss_seg"] = self.weight_seg * F.binary_cross_entropy_with_logits(
                seg_logits, seg_target, pos_weight=pos_weight
            )
        if self.weight_pv_seg > 0:
            losses["loss_pv_seg"] = self.weight_pv_seg * self.pv_seg_loss(outputs, targets)
        losses.update(self.one_to_many_losses(outputs.get("one2many"), targets, num_gt))
        if self.weight_depth > 0:
            term = self.depth_term(outputs, targets)
            if term is not None:
                losses["loss_depth"] = self.weight_depth * term
        for key, value in outputs.get("aux_losses", {}).items():
            losses[key] = value
        losses["loss"] = torch.stack(list(losses.values())).sum()
        return losses

    def one_to_many_losses(
        self, one2many: dict | None, targets: list[dict[str, torch.Tensor]], num_gt: float
    ) -> dict[str, torch.Tensor]:
        """The one-to-many group's weighted terms (``{}`` without it): its layers against the GT repeated
        ``k`` times."""
        if one2many is None or one2many["weight"] <= 0:
            return {}
        k, weight, layers = int(one2many["k"]), float(one2many["weight"]), one2many["layers"]
        repeated = repeat_targets(targets, k)
        losses = {}
        for i, layer in enumerate(layers):
            prefix = "o2m." if i == len(layers) - 1 else f"o2m.d{i}."
            terms = self.layer_losses(layer["pred_logits"], layer["pred_points"], repeated, num_gt * k)
            losses.update({prefix + key: weight * value for key, value in terms.items()})
        return losses

    def pv_seg_loss(self, outputs: dict, targets: list[dict[str, torch.Tensor]]) -> torch.Tensor:
        """Unweighted PV segmentation BCE: ``outputs["pv_seg"]`` (B, N, C, h, w) logits against the stacked
        ``targets[b]["pv_seg"]`` (N, C, h, w), the mean over the elements of the views ``outputs
        ["pv_seg_mask"]`` (B, N) bool marks available (all views without a mask)."""
        logits = outputs.get("pv_seg")
        if logits is None:
            raise ValueError(
                "MapCriterion: weight_pv_seg > 0 but the model gives no 'pv_seg' (build it with pv_seg=True)"
            )
        if any(t.get("pv_seg") is None for t in targets):
            raise ValueError("MapCriterion: weight_pv_seg > 0 but the targets have no 'pv_seg' masks")
        target = torch.stack([t["pv_seg"] for t in targets]).to(logits)
        if target.shape != logits.shape:
            raise ValueError(
                f"MapCriterion: pv_seg targets {tuple(target.shape)} do not match pv_seg "
                f"{tuple(logits.shape)}"
            )
        mask = outputs.get("pv_seg_mask")
        mask = torch.ones(logits.shape[:2], dtype=torch.bool, device=logits.device) if mask is None else mask
        if tuple(mask.shape) != tuple(logits.shape[:2]):
            raise ValueError(
                f"MapCriterion: pv_seg_mask {tuple(mask.shape)} does not match pv_seg {tuple(logits.shape)}"
            )
        per_pixel = F.binary_cross_entropy_with_logits(
            logits, target, pos_weight=logits.new_tensor(self.pv_seg_pos_weight), reduction="none"
        )
        weight = mask.to(logits.dtype)[:, :, None, None, None]
        return (per_pixel * weight).sum() / (weight.sum() * per_pixel[0, 0].numel()).clamp(min=1.0)

    def depth_term(self, outputs: dict, targets: list[dict[str, torch.Tensor]]) -> torch.Tensor | None:
        """The unweighted depth loss, or None when a target has no ``depth`` (said once in the log)."""
        if outputs.get("pv_depth") is None:
            raise ValueError(
                "MapCriterion: weight_depth > 0 but the model gives no 'pv_depth' (build it with "
                "depth_bins > 0)"
            )
        if not all("depth" in t for t in targets):
            if not self._said_no_depth:
                log.warning(
                    "MapCriterion: weight_depth > 0 but the batch has no depth targets: depth loss off "
                    "(SynthRoad renders them; the nuScenes and Argoverse 2 readers give them with "
                    "data.lidar_depth=true)"
                )
                self._said_no_depth = True
            return None
        depth = [t["depth"] for t in targets]
        if len({tuple(d.shape) for d in depth}) != 1:
            raise ValueError(
                f"MapCriterion: depth targets differ in shape: {[tuple(d.shape) for d in depth]}"
            )
        return depth_loss(outputs["pv_depth"], torch.stack(depth), outputs.get("pv_depth_mask"))

    def extra_repr(self) -> str:
        return (
            f"num_classes={self.num_classes}, weights=(cls {self.weight_cls}, pts {self.weight_pts}, "
            f"dir {self.weight_dir}, seg {self.weight_seg}, pv_seg {self.weight_pv_seg}, "
            f"depth {self.weight_depth})"
        )
