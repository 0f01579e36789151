"""MapTR's Chamfer-distance average precision for vectorized HD maps, vectorized with numpy and shapely 2.

The protocol (MapTR, ``projects/mmdet3d_plugin/datasets/map_utils``), reproduced exactly:

1. every polyline, predicted or ground truth (GT), is resampled to ``num_points`` = 100 points evenly spaced
   by arc length (shapely ``LineString.interpolate`` at ``np.linspace(0, length, 100)``);
2. a prediction/GT pair of the same class and sample is *gated*: it gets a score only when the
   ``buffer_width`` = 2 m buffers (flat caps, mitre joins) of the two resampled lines intersect, otherwise its
   score is -100 (it can never match);
3. score = -(mean over prediction points of the distance to the nearest GT point + mean over GT points of the
   distance to the nearest prediction point) / 2, on the resampled points (the Chamfer distance, negated);
4. per sample and class, predictions in descending confidence take their single best-scoring GT (first in
   input order on ties) when that score is >= -threshold and the GT is still free; otherwise they are false
   positives (no second choice). A sample with no GT of the class makes all its predictions false positives;
   predictions with fewer than 2 points are dropped; a zero-length line never matches;
5. per class and threshold, TP/FP are pooled over all samples in descending confidence and AP is VOC's
   'area' AP (monotone precision envelope); a class's AP is the mean over thresholds; mAP is the mean over
   the classes that have GT.

IoU AP (``metric="iou"``, MapTRv2's ``iou`` metric): steps 1, 4 and 5 as above, with a pair's score the IoU
of its 1 m buffers (:mod:`~safemap_geo.eval.iou`), matched when >= the IoU threshold, over the thresholds
0.50:0.05:0.95. Threshold sets by name: :mod:`~safemap_geo.eval.thresholds`; the matching and the AP:
:mod:`~safemap_geo.eval.matching`.

Conventions: points are (x, y) in metres in the ego frame; thresholds and widths in metres; APs are fractions
in [0, 1]. Confidence ties are broken by input order (sample order, then order within the sample).

Speed: candidate pairs are pruned with exact lower bounds of the Chamfer distance and only the pairs that
can match at some threshold are gated (:mod:`~safemap_geo.eval.gating`); ``gate="geos"`` gates every such
pair with GEOS. Resampling is :mod:`~safemap_geo.eval.resample`.

Difference from MapTR's code: with ``eval_use_same_gt_sample_num_flag``, MapTR keeps a *prediction* that
already has exactly 100 points as it is instead of resampling it; here every polyline is resampled (the two
agree whenever such points are evenly spaced).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from scipy.special import expit

from .gating import BUFFER_WIDTH, UNMATCHED_SCORE, close_pairs, pairs_by_group, score_matrix
from .io import DEFAULT_CLASS_NAMES, InstanceSet, pack_samples, to_numpy
from .iou import IOU_BUFFER, iou_pairs
from .matching import ap_table, average_precision, best_gt, matched_gt, true_positives
from .resample import NUM_POINTS, has_length, resample_packed, resample_polylines
from .thresholds import THRESHOLD_SETS, check_metric, threshold_set

__all__ = [
    "BUFFER_WIDTH",
    "CHUNK_SAMPLES",
    "DEFAULT_THRESHOLDS",
    "NUM_POINTS",
    "UNMATCHED_SCORE",
    "average_precision",
    "decode_predictions",
    "evaluate",
    "resample_polylines",
    "score_matrix",
]

DEFAULT_THRESHOLDS: tuple[float, ...] = THRESHOLD_SETS["maptr"]
CHUNK_SAMPLES = 1024  # samples per scoring block, bounds memory on large data sets


# --------------------------------------------------------------------------------------------- evaluate


def _check_options(gate: str, num_points: int, buffer_width: float) -> None:
    if gate not in ("fast", "geos"):
        raise ValueError(f"gate must be 'fast' or 'geos', got {gate!r}")
    if num_points < 2 or not buffer_width > 0:
        raise ValueError(f"need num_points >= 2 and buffer_width > 0, got {num_points}, {buffer_width}")


def _pack_data_sets(
    predictions: Sequence[Mapping[str, Any]], ground_truth: Sequence[Mapping[str, Any]], num_classes: int
) -> tuple[InstanceSet, InstanceSet]:
    """Both data sets validated and flattened (:func:`~safemap_geo.eval.io.pack_samples`), of one length."""
    preds = pack_samples(predictions, num_classes, "predictions")
    gts = pack_samples(ground_truth, num_classes, "ground_truth")
    if preds.num_samples != gts.num_samples:
        raise ValueError(f"{preds.num_samples} prediction samples but {gts.num_samples} ground-truth samples")
    return preds, gts


def _resampled(instances: InstanceSet, num_points: int) -> tuple[tuple[np.ndarray, np.ndarray], np.ndarray]:
    """(x, y) planes (N, num_points) of the resampled polylines, and (N,) bool: the polyline has length."""
    pts = resample_packed(instances.vertices, instances.counts, num_points)[:2]
    return pts, has_length(*pts)


def _pair_scores(
    planes: tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]],
    pairs: tuple[np.ndarray, np.ndarray],
    options: tuple[str, float, float, str],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(ip, ig, score) of the candidate ``pairs`` (ip, ig) of the (pred, GT) ``planes`` that can match, with
    ``options`` = (metric, max_dist, width, gate): -Chamfer distance of the gated pairs within ``max_dist``
    (``chamfer``), or the IoU of the buffers where it is > 0 (``iou``)."""
    metric, max_dist, width, gate = options
    if metric == "iou":
        return iou_pairs(*planes, *pairs, width)
    return close_pairs(*planes, *pairs, max_dist, width, gate)


def _score_all(
    preds: InstanceSet,
    gts: InstanceSet,
    resampled: tuple[tuple[np.ndarray, np.ndarray], np.ndarray, tuple[np.ndarray, np.ndarray], np.ndarray],
    num_classes: int,
    metric: str,
    max_dist: float,
    width: float,
    gate: str,
) -> tuple[np.ndarray, np.ndarray]:
    """Best GT of every prediction, in blocks of samples; ``resampled`` = (pred planes, pred has length, GT
    planes, GT has length) (:func:`_resampled`).

    Returns:
        best: (N_p,) best score (-inf when no GT can match it at any threshold); arg: (N_p,) global GT index.
    """
    pred_pts, pred_ok, gt_pts, gt_ok = resampled
    best = np.full(len(preds), -np.inf)
    arg = np.full(len(preds), -1, dtype=np.int64)
    group_p = preds.sample * num_classes + preds.labels
    group_g = gts.sample * num_classes + gts.labels
    for s0 in range(0, max(preds.num_samples, 1), CHUNK_SAMPLES):
        s1 = s0 + CHUNK_SAMPLES
        p_lo, p_hi = np.searchsorted(preds.sample, [s0, s1])
        g_lo, g_hi = np.searchsorted(gts.sample, [s0, s1])
        p_idx = p_lo + np.flatnonzero(pred_ok[p_lo:p_hi])
        g_idx = g_lo + np.flatnonzero(gt_ok[g_lo:g_hi])
        g_idx = g_idx[np.argsort(group_g[g_idx], kind="stable")]
        ip, ig = pairs_by_group(group_p[p_idx], group_g[g_idx])
        if ip.size == 0:
            continue
        pred = (pred_pts[0][p_idx], pred_pts[1][p_idx])
        gt = (gt_pts[0][g_idx], gt_pts[1][g_idx])
        ip, ig, score = _pair_scores((pred, gt), (ip, ig), (metric, max_dist, width, gate))
        b, a = best_gt(ip, g_idx[ig], score, p_idx.shape[0])
        best[p_idx], arg[p_idx] = b, a
    return best, arg


def _match_record(
    preds: InstanceSet,
    gts: InstanceSet,
    tp_by_thr: Sequence[np.ndarray],
    thr: tuple[float, ...],
    num_classes: int,
    arg: np.ndarray,
) -> dict[str, np.ndarray]:
    """:func:`evaluate`'s ``matches``: the record that re-scores any reweighting of the samples."""
    gt_counts = np.bincount(gts.sample * num_classes + gts.labels, minlength=gts.num_samples * num_classes)
    return {
        "sample": preds.sample.astype(np.int64),
        "labels": preds.labels.astype(np.int64),
        "scores": preds.scores.astype(np.float64),
        "tp": np.stack(tp_by_thr) if tp_by_thr else np.zeros((0, len(preds)), dtype=bool),
        "gt_index": np.stack([matched_gt(tp, arg) for tp in tp_by_thr]).reshape(len(thr), len(preds)),
        "gt_counts": gt_counts.reshape(gts.num_samples, num_classes).astype(np.int64),
        "thresholds": np.asarray(thr, dtype=np.float64),
    }


def evaluate(
    predictions: Sequence[Mapping[str, Any]],
    ground_truth: Sequence[Mapping[str, Any]],
    class_names: Sequence[str] = DEFAULT_CLASS_NAMES,
    thresholds: Sequence[float] | str | None = None,
    *,
    metric: str = "chamfer",
    num_points: int = NUM_POINTS,
    buffer_width: float | None = None,
    gate: str = "fast",
    return_matches: bool = False,
) -> dict[str, Any]:
    """MapTR's Chamfer AP (or MapTRv2's IoU AP) of a data set.

    Args:
        predictions: one dict per sample: ``pts`` (K polylines (P_k, 2) in metres, or a (K, P, 2) array),
            ``labels`` (K,) int in ``[0, len(class_names))``, ``scores`` (K,) float.
        ground_truth: one dict per sample, same order: ``pts`` and ``labels``.
        class_names: class index -> name.
        thresholds: a set name (:data:`~safemap_geo.eval.thresholds.THRESHOLD_SETS`) or a list: Chamfer
            thresholds in metres, each in (0, 100), or IoU thresholds in (0, 1]; None: the metric's default
            set (``maptr`` = 0.5, 1.0, 1.5 m; ``iou`` = 0.50:0.05:0.95).
        metric: ``chamfer`` (a pair's score is minus its Chamfer distance, gated by 2 m buffers) or ``iou``
            (the IoU of its 1 m buffers, :mod:`~safemap_geo.eval.iou`); the matching is the same.
        num_points: resampling points per polyline (MapTR: 100).
        buffer_width: Chamfer gating buffer width in metres (MapTR: 2), or the IoU buffer (MapTR: 1); None:
            the metric's.
        gate: ``"fast"`` (settle obviously overlapping buffers without GEOS) or ``"geos"`` (GEOS buffers for
            every pair that can match); both give MapTR's result (Chamfer only).
        return_matches: also return ``matches``, the match record that re-scores any reweighting of the
            samples without matching again (:mod:`~safemap_geo.eval.bootstrap`): ``sample`` (N,) int64,
            ``labels`` (N,) int64, ``scores`` (N,) float64 of every prediction in input order, ``tp`` (T, N)
            bool per threshold, ``gt_index`` (T, N) int64 the GT each TP matched (its index among all GT
            instances, sample-major in input order; -1 for a false positive), ``gt_counts`` (S, C) int64 GT
            instances per sample and class, ``thresholds``.

    Returns:
        dict with ``mAP`` (float), ``AP`` {class: float}, ``AP_thr`` {class: {threshold: float}}, ``mAP_thr``
        {threshold: float}, ``recall`` {class: {threshold: final recall}}, ``num_gts`` {class: int},
        ``num_preds`` {class: int}, ``thresholds`` (list), ``class_names`` (list), ``metric`` and
        ``threshold_set`` (the set's name). APs are fractions; a class without GT has AP 0 and is left out of
        mAP (mAP is 0 when no class has GT).

    Raises:
        ValueError: malformed input (the message names the sample), mismatched lengths, bad thresholds.
    """
    names = tuple(class_names)
    metric = check_metric(metric)
    set_name, thr = threshold_set(thresholds, metric)
    width = (IOU_BUFFER if metric == "iou" else BUFFER_WIDTH) if buffer_width is None else buffer_width
    _check_options(gate, num_points, width)
    preds, gts = _pack_data_sets(predictions, ground_truth, len(names))

    resampled = (*_resampled(preds, num_points), *_resampled(gts, num_points))
    best, arg = _score_all(preds, gts, resampled, len(names), metric, max(thr), width, gate)

    order = np.argsort(-preds.scores, kind="stable")
    min_scores = thr if metric == "iou" else tuple(-t for t in thr)
    tp_by_thr = [true_positives(order, best, arg, m) for m in min_scores]
    result = ap_table(preds.labels, gts.labels, order, tp_by_thr, names, thr)
    result.update(metric=metric, threshold_set=set_name)
    if return_matches:
        result["matches"] = _match_record(preds, gts, tp_by_thr, thr, len(names), arg)
    return result


# ----------------------------------------------------------------------------------------------- decoding


def decode_predictions(logits: Any, points: Any, k: int = 50) -> list[dict[str, np.ndarray]]:
    """MapTR's NMS-free decoding: sigmoid over queries x classes, top-k, label = flat index mod classes.

    Args:
        logits: (Q, C) or (B, Q, C) classification logits (numpy, or anything with ``__array__`` such as a
            torch tensor; tensors are detached and moved to the CPU, torch is never imported).
        points: (Q, P, 2) or (B, Q, P, 2) polyline points in metres, ego frame.
        k: detections kept per sample (at most Q * C).

    Returns:
        One dict per sample (one for unbatched input) in :func:`evaluate`'s format: ``pts`` (k, P, 2)
        float64, ``labels`` (k,) int64, ``scores`` (k,) float64 in descending order, and ``query`` (k,) int64
        (the query index, flat index // C).
    """
    lg = np.asarray(to_numpy(logits), dtype=np.float64)
    pt = np.asarray(to_numpy(points), dtype=np.float64)
    if lg.ndim == 2:
        lg, pt = lg[None], pt[None]
    if lg.ndim != 3 or pt.ndim != 4 or pt.shape[-1] != 2 or pt.shape[:2] != lg.shape[:2]:
        raise ValueError(
            f"expected logits (Q, C) / (B, Q, C) and points (Q, P, 2) / (B, Q, P, 2) with matching B and Q, "
            f"got {np.shape(logits)} and {np.shape(points)}"
        )
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    b, q, c = lg.shape
    scores = expit(lg.reshape(b, q * c))  # sigmoid
    top = np.argsort(-scores, axis=1, kind="stable")[:, : min(k, q * c)]
    out = []
    for i in range(b):
        query = top[i] // c
        out.append(
            {
                "pts": pt[i, query],
                "labels": (top[i] % c).astype(np.int64),
                "scores": scores[i, top[i]],
                "query": query.astype(np.int64),
            }
        )
    return out
