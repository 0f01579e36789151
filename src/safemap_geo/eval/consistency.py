"""MapTracker's consistency-aware mAP (C-mAP) of map elements tracked through sequences.

The rule (MapTracker, ``tools/tracking/calculate_cmap.py``): predictions below ``score_threshold`` (0.4)
are left out; the remaining ones are matched to the GT frame by frame exactly as for Chamfer AP (or IoU AP);
then, walking each sequence's frames in time order, the first predicted track that a GT instance is matched
to is remembered, and a later true positive on that GT instance from another predicted track counts as a
false positive. AP is computed from these flags as usual; C-mAP <= the mAP of the same predictions.

Inputs: per-sample prediction dicts with ``pts``, ``labels``, ``scores`` and ``ids`` (K,) int track ids
(:mod:`~safemap_geo.eval.tracker` gives any model's predictions track ids), per-sample GT dicts with
``pts``, ``labels`` and ``ids`` (K,) int instance ids stable across the frames of a sequence, and the
sequence of each sample. Samples of one sequence must come in time order (sequences may interleave).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .chamfer_ap import evaluate
from .io import DEFAULT_CLASS_NAMES, to_numpy
from .matching import ap_table

__all__ = ["SCORE_THRESHOLD", "consistent_true_positives", "evaluate_cmap"]

SCORE_THRESHOLD = 0.4  # MapTracker's confidence below which predictions are not scored by C-mAP


def consistent_true_positives(
    tp: np.ndarray,
    gt_index: np.ndarray,
    labels: np.ndarray,
    pred_ids: np.ndarray,
    gt_ids: np.ndarray,
    sequence: np.ndarray,
) -> np.ndarray:
    """TP flags with MapTracker's consistency rule applied.

    Args:
        tp: (T, N) bool TP flags per threshold, predictions in sample order (time order within a sequence).
        gt_index: (T, N) int64, the GT instance each TP matched (index into ``gt_ids``), -1 elsewhere.
        labels: (N,) class of each prediction.
        pred_ids: (N,) track id of each prediction.
        gt_ids: (G,) instance id of each GT instance.
        sequence: (N,) the sequence of each prediction's sample.

    Returns:
        (T, N) bool: a TP stays a TP only when its track is the first track that its GT instance (keyed by
        sequence, class and instance id) was matched to.
    """
    tp = np.asarray(tp, dtype=bool)
    if tp.ndim != 2 or np.shape(gt_index) != tp.shape:
        raise ValueError(f"tp and gt_index must both be (T, N), got {tp.shape} and {np.shape(gt_index)}")
    n = tp.shape[1]
    for name, arr in (("labels", labels), ("pred_ids", pred_ids), ("sequence", sequence)):
        if np.shape(arr) != (n,):
            raise ValueError(f"{name} must have one entry per prediction ({n}), got shape {np.shape(arr)}")
    out = np.zeros_like(tp)
    for t in range(tp.shape[0]):
        sel = np.flatnonzero(tp[t])  # ascending: sample order, i.e. time order within each sequence
        if sel.size == 0:
            continue
        key = np.stack(
            [np.asarray(sequence)[sel], np.asarray(labels)[sel], np.asarray(gt_ids)[gt_index[t, sel]]]
        )
        _, first, inverse = np.unique(key, axis=1, return_index=True, return_inverse=True)
        owner = np.asarray(pred_ids)[sel][first][inverse.reshape(-1)]
        out[t, sel] = np.asarray(pred_ids)[sel] == owner
    return out


def _ids(sample: Mapping[str, Any], kind: str, i: int) -> np.ndarray:
    if "ids" not in sample:
        raise ValueError(f"{kind}[{i}]: C-mAP needs 'ids' (track ids of predictions, instance ids of GT)")
    ids = np.asarray(to_numpy(sample["ids"])).reshape(-1)
    if ids.shape[0] != len(sample["pts"]) or (ids.size and not np.issubdtype(ids.dtype, np.integer)):
        raise ValueError(f"{kind}[{i}]: 'ids' must be {len(sample['pts'])} integers, got {ids.tolist()[:5]}")
    return ids.astype(np.int64)


def _kept_predictions(predictions: Sequence[Mapping[str, Any]], score_threshold: float) -> list[dict]:
    """Predictions with at least 2 points and a score above ``score_threshold``, ``ids`` following."""
    out = []
    for i, p in enumerate(predictions):
        ids = _ids(p, "predictions", i)
        scores = np.asarray(to_numpy(p["scores"]), dtype=np.float64).reshape(-1)
        pts = [np.asarray(to_numpy(q)) for q in p["pts"]]
        keep = [k for k in range(len(pts)) if scores[k] > score_threshold and len(pts[k]) >= 2]
        labels = np.asarray(to_numpy(p["labels"])).reshape(-1)
        out.append(
            {"pts": [pts[k] for k in keep], "labels": labels[keep], "scores": scores[keep], "ids": ids[keep]}
        )
    return out


def evaluate_cmap(
    predictions: Sequence[Mapping[str, Any]],
    ground_truth: Sequence[Mapping[str, Any]],
    sequences: Sequence[Any],
    class_names: Sequence[str] = DEFAULT_CLASS_NAMES,
    thresholds: Sequence[float] | str | None = None,
    *,
    metric: str = "chamfer",
    score_threshold: float = SCORE_THRESHOLD,
) -> dict[str, Any]:
    """C-mAP of tracked predictions over sequences (module docstring).

    Args:
        predictions, ground_truth: per-sample dicts with ``ids`` (module docstring).
        sequences: (S,) the sequence of each sample (any hashable labels).
        class_names, thresholds, metric: as :func:`~safemap_geo.eval.chamfer_ap.evaluate`.
        score_threshold: predictions scoring at most this are left out (MapTracker: 0.4).

    Returns:
        :func:`~safemap_geo.eval.matching.ap_table`'s dict of the consistency-aware flags (its ``mAP`` is the
        C-mAP), with ``mAP_same_predictions`` (the mAP of the predictions kept, without the rule),
        ``metric``, ``threshold_set`` and ``score_threshold``.
    """
    if len(sequences) != len(ground_truth):
        raise ValueError(f"{len(sequences)} sequence labels for {len(ground_truth)} samples")
    kept = _kept_predictions(predictions, float(score_threshold))
    gt_ids = np.concatenate(
        [_ids(g, "ground_truth", i) for i, g in enumerate(ground_truth)] or [np.zeros(0, int)]
    )
    plain = evaluate(kept, ground_truth, class_names, thresholds, metric=metric, return_matches=True)
    m = plain.pop("matches")
    _, seq = np.unique(np.asarray([str(s) for s in sequences]), return_inverse=True)
    pred_ids = np.concatenate([k["ids"] for k in kept] or [np.zeros(0, np.int64)]).astype(np.int64)
    tp = consistent_true_positives(m["tp"], m["gt_index"], m["labels"], pred_ids, gt_ids, seq[m["sample"]])
    gt_labels = np.concatenate(
        [np.asarray(to_numpy(g["labels"])).reshape(-1) for g in ground_truth] or [np.zeros(0)]
    )
    order = np.argsort(-m["scores"], kind="stable")
    result = ap_table(
        m["labels"],
        gt_labels.astype(np.int64),
        order,
        list(tp),
        tuple(class_names),
        tuple(plain["thresholds"]),
    )
    result.update(
        mAP_same_predictions=plain["mAP"],
        metric=plain["metric"],
        threshold_set=plain["threshold_set"],
        score_threshold=float(score_threshold),
    )
    return result
