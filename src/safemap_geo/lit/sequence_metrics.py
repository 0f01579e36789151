"""C-mAP on sequence data: the model's predictions on every frame of each sequence item, tracked post hoc.

A SynthRoad sequence item holds the current key frame and its ``T`` previous key frames with their GT and
instance ids (``meta["gt_ids"]``, ``meta["prev_gt"]``). :func:`previous_predictions` runs the model on each
previous frame with every view (a model that reads a previous frame gets the older frames of the item when
there are enough, else none); :func:`cmap_of` orders each item's frames oldest first, gives the predictions
track ids with :func:`~safemap_geo.eval.tracker.track_sequence` (whatever the model, so C-mAP applies to
models that do not track) and scores MapTracker's C-mAP (:func:`~safemap_geo.eval.consistency.evaluate_cmap`)
over all items, each item its own sequence.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch
from torch import nn

from safemap_geo.eval.consistency import evaluate_cmap
from safemap_geo.eval.tracker import track_sequence
from safemap_geo.eval.window import clip_samples
from safemap_geo.geometry.bev_grid import BevGrid
from safemap_geo.lit import metrics
from safemap_geo.models.temporal import TemporalInputs

__all__ = ["SequenceRecord", "check_cmap", "cmap_of", "has_sequence_gt", "previous_predictions", "records_of"]

# per item: (previous frames' predictions t-1 first, previous frames' GT t-1 first, current GT ids,
# (T, 4, 4) current ego -> previous ego transforms)
SequenceRecord = tuple[list[dict[str, Any]], list[dict[str, Any]], np.ndarray, np.ndarray]


def has_sequence_gt(batch: Mapping[str, Any]) -> bool:
    """Whether the batch's items carry previous frames with GT instance ids (SynthRoad sequences)."""
    metas = batch.get("meta") or []
    return "prev_images" in batch and bool(metas) and all("prev_gt" in m and "gt_ids" in m for m in metas)


def check_cmap(also: Sequence[str], batch: Mapping[str, Any], conditions: Sequence[Any]) -> bool:
    """Whether C-mAP is scored (``"cmap" in also``); refuses it without sequence GT or a full condition."""
    if "cmap" not in also:
        return False
    if not has_sequence_gt(batch):
        raise ValueError(
            "eval.also=[cmap] needs sequence data whose items carry GT instance ids (SynthRoad, nuScenes "
            "or Argoverse 2 with data.sequence.frames >= 1)"
        )
    if "full" not in {str(c) for c in conditions}:
        raise ValueError("eval.also=[cmap] scores the full condition: add full to eval.conditions")
    return True


def _older_frames(batch: Mapping[str, Any], j: int, device: Any) -> TemporalInputs:
    """Frame ``t-j``'s own previous frames (``t-j-1``, ...) as model inputs, poses relative to ``t-j``."""
    images = torch.as_tensor(batch["prev_images"])[:, j:].to(device)
    poses = torch.as_tensor(batch["prev_T_ego"]).to(device=device, dtype=torch.float64)
    rel = poses[:, j:] @ torch.linalg.inv(poses[:, j - 1 : j])  # frame t-j ego -> older frame ego
    mask = torch.ones(images.shape[:3], dtype=torch.bool, device=device)
    return TemporalInputs(images, mask, rel.to(images.dtype))


@torch.no_grad()
def previous_predictions(
    model: nn.Module, batch: Mapping[str, Any], grid: BevGrid, top_k: int, device: Any, reads_previous: bool
) -> list[list[dict[str, Any]]]:
    """Per item, the decoded predictions of each previous frame (t-1 first), every view available."""
    prev_images = torch.as_tensor(batch["prev_images"])
    b, t, n = prev_images.shape[:3]
    need = int(getattr(model, "temporal_frame", 1))
    calibration = metrics.calibration_inputs(batch, device)
    mask = torch.ones(b, n, dtype=torch.bool, device=device)
    out: list[list[dict[str, Any]]] = [[] for _ in range(b)]
    for j in range(1, t + 1):
        kwargs = {}
        if reads_previous and t - j >= need:
            kwargs["prev"] = _older_frames(batch, j, device)
        outputs = model(prev_images[:, j - 1].to(device), view_mask=mask, **calibration, **kwargs)
        for i, pred in enumerate(metrics.decode_outputs(outputs, grid, top_k)):
            out[i].append(pred)
    return out


def records_of(batch: Mapping[str, Any], preds: list[list[dict[str, Any]]]) -> list[SequenceRecord]:
    """The batch's :data:`SequenceRecord` per item, from :func:`previous_predictions`' output."""
    poses = torch.as_tensor(batch["prev_T_ego"]).double().cpu().numpy()
    return [
        (p, list(m["prev_gt"]), np.asarray(m["gt_ids"], dtype=np.int64), poses[i])
        for i, (p, m) in enumerate(zip(preds, batch["meta"]))
    ]


def _frames_of(record: SequenceRecord, current_pred: dict, current_gt: dict):
    """One item's frames oldest first: predictions, GT with ``ids``, and each frame -> previous transforms."""
    prev_preds, prev_gt, gt_ids, curr_to_prev = record
    preds = [*prev_preds[::-1], current_pred]
    gts = [*({"pts": g["pts"], "labels": g["labels"], "ids": g["ids"]} for g in prev_gt[::-1])]
    gts.append({**current_gt, "ids": gt_ids})
    to_older = [*curr_to_prev[::-1], np.eye(4)]  # current ego -> each frame's ego, oldest first
    step = [np.eye(4)] + [to_older[f - 1] @ np.linalg.inv(to_older[f]) for f in range(1, len(to_older))]
    return preds, gts, step


def cmap_of(
    records: Sequence[SequenceRecord],
    current_preds: Sequence[dict],
    current_gts: Sequence[dict],
    class_names: Sequence[str],
    scoring: Any,
) -> dict[str, Any]:
    """C-mAP over the items (module docstring), in the scoring's metric and thresholds and map range."""
    preds, gts, sequences = [], [], []
    for k, (record, pred, gt) in enumerate(zip(records, current_preds, current_gts)):
        p, g, step = _frames_of(record, pred, gt)
        ids = track_sequence(p, step, score_threshold=scoring.cmap_score_threshold)
        preds += [{**f, "ids": i} for f, i in zip(p, ids)]
        gts += g
        sequences += [k] * len(p)
    if scoring.window is not None:
        preds, gts = clip_samples(preds, scoring.window), clip_samples(gts, scoring.window)
    result = evaluate_cmap(
        preds,
        gts,
        sequences,
        tuple(class_names),
        scoring.thresholds,
        metric=scoring.metric,
        score_threshold=scoring.cmap_score_threshold,
    )
    return {
        "mAP": float(result["mAP"]),
        "AP": {str(c): float(v) for c, v in result["AP"].items()},
        "thresholds": result["threshold_set"],
        "mAP_same_predictions": float(result["mAP_same_predictions"]),
        "score_threshold": float(result["score_threshold"]),
        "frames": len(preds),
    }
