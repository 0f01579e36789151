"""Glue between model outputs / batches (torch) and the evaluator (numpy, ``safemap_geo.eval``).

- :func:`decode_outputs`: ``pred_logits`` (B, Q, C) and ``pred_points`` (B, Q, P, 2) normalised -> per
  sample top-k predictions in metres (MapTR's protocol: sigmoid over queries x classes, top-k, label = index
  mod C) through ``eval.decode_predictions``; the normalised -> metric conversion is ``BevGrid``'s.
- :func:`ground_truth`: the batch's GT vectors as numpy.
- :func:`score`: Chamfer AP of a list of samples (``eval.chamfer_ap.evaluate``) ->
  ``{"mAP", "AP": {class: ap}}``, and on request the match record of the scene bootstrap (``eval.bootstrap``).
- :func:`sample_keys`: stable per-sample identities (the dataset index) for seeding and de-duplication.
- :func:`sample_scenes`: the scene of each sample (real data: ``meta["scene"]``), for the scene bootstrap.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch

from safemap_geo.geometry.bev_grid import BevGrid
from safemap_geo.utils.conventions import CLASSES

__all__ = [
    "CLASS_NAMES",
    "calibration_inputs",
    "decode_outputs",
    "ground_truth",
    "sample_keys",
    "sample_scenes",
    "score",
]

CLASS_NAMES = CLASSES


def sample_keys(batch: Mapping[str, Any], fallback_offset: Any = None) -> list[Any]:
    """One hashable key per sample: ``meta[i]["index"]`` when the data set gives it, else ``(offset, i)``."""
    b = len(batch["gt_labels"])
    metas = batch.get("meta") or [None] * b
    keys: list[Any] = []
    for i, meta in enumerate(metas):
        if isinstance(meta, Mapping) and "index" in meta:
            keys.append(int(meta["index"]))
        else:
            keys.append((fallback_offset, i))
    return keys


def sample_scenes(batch: Mapping[str, Any], keys: Sequence[Any]) -> list[str]:
    """One scene label per sample: ``meta[i]["scene"]`` when the data set gives it (the key frames of one
    nuScenes / AV2 scene share it), else the sample's key (every SynthRoad sample is its own scene)."""
    metas = batch.get("meta") or [None] * len(keys)
    return [
        str(m["scene"]) if isinstance(m, Mapping) and m.get("scene") is not None else str(k)
        for m, k in zip(metas, keys)
    ]


def calibration_inputs(
    batch: Mapping[str, Any], device: torch.device | str | None = None, index: Sequence[int] | None = None
) -> dict[str, torch.Tensor]:
    """The batch's per-sample calibration as model keyword arguments: ``{intrinsics (B, N, 3, 3), ego_T_cam
    (B, N, 4, 4)}`` (rows ``index`` only when given, on ``device``), or ``{}`` when the batch carries none."""
    if batch.get("intrinsics") is None or batch.get("ego_T_cam") is None:
        return {}
    out = {}
    for key in ("intrinsics", "ego_T_cam"):
        t = torch.as_tensor(batch[key])
        t = t[list(index)] if index is not None else t
        out[key] = t.to(device) if device is not None else t
    return out


def decode_outputs(
    outputs: Mapping[str, torch.Tensor], grid: BevGrid, top_k: int = 50
) -> list[dict[str, np.ndarray]]:
    """Top-k predictions per sample in metres.

    Args:
        outputs: ``pred_logits`` (B, Q, C) and ``pred_points`` (B, Q, P, 2) normalised to the window.
        grid: the window (normalised -> metres).
        top_k: predictions kept per sample.

    Returns:
        B dicts ``pts`` (K, P, 2) float metres, ``labels`` (K,) int, ``scores`` (K,) float (as the evaluator's
        ``decode_predictions`` gives them), K = min(top_k, Q * C).
    """
    from safemap_geo.eval.chamfer_ap import decode_predictions

    logits, points = outputs["pred_logits"], outputs["pred_points"]
    if logits.ndim != 3 or points.ndim != 4 or points.shape[-1] != 2 or points.shape[:2] != logits.shape[:2]:
        raise ValueError(
            "decode_outputs: need pred_logits (B, Q, C) and pred_points (B, Q, P, 2), got "
            f"{tuple(logits.shape)} "
            f"and {tuple(points.shape)}"
        )
    metric = grid.normalized_to_metric(points.detach().float()).cpu().numpy()
    logits_np = logits.detach().float().cpu().numpy()
    return decode_predictions(logits_np, metric, k=int(top_k))


def ground_truth(batch: Mapping[str, Any]) -> list[dict[str, Any]]:
    """B dicts ``pts`` (list of (P_k, 2) float arrays, metres) and ``labels`` (K,) int64 from a collated
    batch."""
    out = []
    for pts, labels in zip(batch["gt_pts"], batch["gt_labels"]):
        out.append(
            {
                "pts": [np.asarray(p, dtype=np.float64) for p in pts],
                "labels": np.asarray(torch.as_tensor(labels).cpu().numpy(), dtype=np.int64).reshape(-1),
            }
        )
    return out


def score(
    predictions: Sequence[Mapping[str, Any]],
    ground_truths: Sequence[Mapping[str, Any]],
    class_names: Sequence[str] = CLASS_NAMES,
    return_matches: bool = False,
) -> dict[str, Any]:
    """Chamfer AP over a data set: ``{"mAP": float, "AP": {class_name: float}}``, plus ``matches`` (the
    match record of ``evaluate(..., return_matches=True)``) when asked."""
    from safemap_geo.eval.chamfer_ap import evaluate

    if len(predictions) != len(ground_truths):
        raise ValueError(f"score: {len(predictions)} predictions for {len(ground_truths)} samples")
    result = evaluate(
        list(predictions), list(ground_truths), class_names=tuple(class_names), return_matches=return_matches
    )
    out = {"mAP": float(result["mAP"]), "AP": {str(k): float(v) for k, v in result["AP"].items()}}
    if return_matches:
        out["matches"] = result["matches"]
    return out
