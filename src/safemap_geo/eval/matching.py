"""Greedy matching and VOC average precision, shared by Chamfer AP, IoU AP and C-mAP.

MapTR's rule, for any pair score where higher is better (Chamfer AP: minus the Chamfer distance; IoU AP: the
IoU): per sample and class, predictions in descending confidence take their single best-scoring GT (first in
input order on ties) when that score is >= the threshold's minimum score and the GT is still free; otherwise
they are false positives (no second choice). TP/FP are pooled over all samples in descending confidence and
AP is VOC's 'area' AP.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["ap_from_tp", "ap_table", "average_precision", "best_gt", "matched_gt", "true_positives"]


def average_precision(recall: np.ndarray, precision: np.ndarray) -> float:
    """VOC 'area' average precision (as mmdet's ``average_precision(mode='area')``).

    Args:
        recall: (D,) recall after each detection, in descending confidence.
        precision: (D,) precision after each detection.

    Returns:
        The area under the monotone precision envelope: with ``mrec = [0, recall, 1]`` and
        ``mpre = [0, precision, 0]``, ``sum((mrec[i+1] - mrec[i]) * envelope[i+1])`` over recall changes.
    """
    mrec = np.concatenate([[0.0], np.asarray(recall, dtype=np.float64), [1.0]])
    mpre = np.concatenate([[0.0], np.asarray(precision, dtype=np.float64), [0.0]])
    mpre = np.maximum.accumulate(mpre[::-1])[::-1]
    i = np.flatnonzero(mrec[1:] != mrec[:-1])
    return float(np.sum((mrec[i + 1] - mrec[i]) * mpre[i + 1]))


def ap_from_tp(tp_sorted: np.ndarray, num_gts: int) -> tuple[float, float]:
    """(D,) bool TP flags in descending confidence -> (AP, final recall), with MapTR's float32 epsilon."""
    eps = np.finfo(np.float32).eps
    tp = np.cumsum(tp_sorted, dtype=np.float64)
    fp = np.cumsum(~tp_sorted, dtype=np.float64)
    recall = tp / max(num_gts, eps)
    precision = tp / np.maximum(tp + fp, eps)
    return average_precision(recall, precision), float(recall[-1]) if recall.size else 0.0


def best_gt(
    ip: np.ndarray, ig: np.ndarray, score: np.ndarray, num_pred: int
) -> tuple[np.ndarray, np.ndarray]:
    """Row-wise max and argmax (first on ties) of a sparse score matrix.

    Args:
        ip, ig, score: (M,) entries; missing entries count as -inf.
        num_pred: number of rows.

    Returns:
        best: (num_pred,) float64 max score per row (-inf for an empty row); arg: (num_pred,) int64 column.
    """
    best = np.full(num_pred, -np.inf)
    arg = np.full(num_pred, -1, dtype=np.int64)
    if ip.size:
        order = np.lexsort((ig, -score, ip))
        rows, first = np.unique(ip[order], return_index=True)
        best[rows] = score[order][first]
        arg[rows] = ig[order][first]
    return best, arg


def true_positives(order: np.ndarray, best: np.ndarray, arg: np.ndarray, min_score: float) -> np.ndarray:
    """Greedy matching of every sample at once.

    Args:
        order: (N,) predictions in descending confidence (stable).
        best, arg: (N,) best score and best GT (global index) of each prediction.
        min_score: the least score that matches (Chamfer AP: minus the threshold in metres; IoU AP: the IoU
            threshold).

    Returns:
        (N,) bool TP flags (indexed like ``best``): a prediction is TP when its best score is >= ``min_score``
        and no higher-ranked eligible prediction took the same GT -- MapTR's loop, since a prediction never
        takes a second choice.
    """
    tp = np.zeros(best.shape[0], dtype=bool)
    ranked = order[best[order] >= min_score]
    _, first = np.unique(arg[ranked], return_index=True)
    tp[ranked[first]] = True
    return tp


def matched_gt(tp: np.ndarray, arg: np.ndarray) -> np.ndarray:
    """(N,) global index of the GT each prediction matched (its best GT where ``tp``), -1 elsewhere."""
    return np.where(tp, arg, -1).astype(np.int64)


def ap_table(
    pred_labels: np.ndarray,
    gt_labels: np.ndarray,
    order: np.ndarray,
    tp_by_thr: Sequence[np.ndarray],
    names: tuple[str, ...],
    thr: tuple[float, ...],
) -> dict[str, Any]:
    """The AP table from the TP flags of every threshold.

    Args:
        pred_labels: (N,) class of each prediction; gt_labels: (G,) class of each GT instance.
        order: (N,) the predictions in descending confidence.
        tp_by_thr: T arrays (N,) bool, the TP flags of each threshold.
        names: class names; thr: the T thresholds.

    Returns:
        ``mAP``, ``AP`` {class: mean over thresholds}, ``AP_thr`` {class: {threshold: AP}}, ``mAP_thr``
        {threshold: mean over the classes with GT}, ``recall`` {class: {threshold: final recall}},
        ``num_gts``, ``num_preds`` {class: int}, ``thresholds`` and ``class_names``; mAP is the mean over the
        classes that have GT (0 when none has).
    """
    result: dict[str, Any] = {"mAP": 0.0, "AP": {}, "AP_thr": {}, "mAP_thr": {}, "recall": {}}
    result.update(num_gts={}, num_preds={}, thresholds=list(thr), class_names=list(names))
    for c, name in enumerate(names):
        ranked = order[pred_labels[order] == c]
        num_gts = int(np.count_nonzero(gt_labels == c))
        aps, recalls = zip(*(ap_from_tp(tp[ranked], num_gts) for tp in tp_by_thr))
        result["AP_thr"][name] = dict(zip(thr, aps))
        result["recall"][name] = dict(zip(thr, recalls))
        result["AP"][name] = float(np.mean(aps))
        result["num_gts"][name] = num_gts
        result["num_preds"][name] = int(ranked.shape[0])
    evaluated = [n for n in names if result["num_gts"][n] > 0]
    for t in thr:
        result["mAP_thr"][t] = (
            float(np.mean([result["AP_thr"][n][t] for n in evaluated])) if evaluated else 0.0
        )
    result["mAP"] = float(np.mean([result["AP"][n] for n in evaluated])) if evaluated else 0.0
    return result
