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

Conventions: points are (x, y) in metres in the ego frame; thresholds and widths in metres; APs are fractions
in [0, 1]. Confidence ties are broken by input order (sample order, then order within the sample).

Speed: a pair can only ever match if its Chamfer distance is <= max(thresholds); a pair farther apart can be
given -100 whatever its gate without changing any TP/FP (it can never be a prediction's winning GT at a
threshold it misses). So candidate pairs (same sample and class) are pruned with exact lower bounds of the
Chamfer distance (bounding-box gap, then mean distance to the other line's box), the survivors get exact
distances in batched numpy, and only the pairs that end up close are gated. A close pair with a point of one
line within ``0.975 * buffer_width`` of the other line and far from every endpoint is certainly inside both
buffers (``_certainly_overlapping``: a geometric argument, with safety margins checked against GEOS); every
other close pair is gated with GEOS buffers exactly as MapTR does. ``gate="geos"`` gates every close pair
with GEOS.

Difference from MapTR's code: with ``eval_use_same_gt_sample_num_flag``, MapTR keeps a *prediction* that
already has exactly 100 points as it is instead of resampling it; here every polyline is resampled (the two
agree whenever such points are evenly spaced).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import shapely
from scipy.special import expit

from .io import DEFAULT_CLASS_NAMES, InstanceSet, _to_numpy, pack_samples

__all__ = [
    "DEFAULT_THRESHOLDS",
    "average_precision",
    "decode_predictions",
    "evaluate",
    "resample_polylines",
    "score_matrix",
]

DEFAULT_THRESHOLDS: tuple[float, ...] = (0.5, 1.0, 1.5)
NUM_POINTS = 100
BUFFER_WIDTH = 2.0
UNMATCHED_SCORE = -100.0  # MapTR's score of a pair whose buffers do not intersect

_SLACK = 1e-9  # metres; lower bounds prune only when they exceed the largest threshold by this much
_CHUNK_PAIRS = 32  # pairs per exact-distance block: (32, 100, 100) float64 = 2.6 MB, stays in cache
_CHUNK_SAMPLES = 1024  # samples per scoring block, bounds memory on large data sets
_BLOCK_ELEMENTS = 1 << 18  # elements per temporary in blocked resampling (2 MB of float64)


# ------------------------------------------------------------------------------------------------ resampling
#
# Internally a set of N lines of P points is kept as two contiguous (N, P) coordinate planes ``x`` and ``y``:
# numpy's inner loops then run over points rather than over the 2 coordinates.


def _first_at_least(values: np.ndarray, step: np.ndarray, length: np.ndarray, num_points: int) -> np.ndarray:
    """Rank of values in each row's distance grid ``g_j = j * step`` (j < num_points - 1), ``g_last = length``.

    Args:
        values: (M, K) non-negative values per row.
        step, length: (M,) grid step and last grid value.
        num_points: grid size.

    Returns:
        (M, K) int64, the first j with ``g_j >= value`` (``num_points`` when none), computed from an estimate
        corrected against the exact grid values (so ties are resolved exactly as a comparison would).
    """

    def grid(j: np.ndarray) -> np.ndarray:
        return np.where(j >= num_points - 1, length[:, None], j * step[:, None])

    with np.errstate(divide="ignore", invalid="ignore"):
        est = np.where(step[:, None] > 0, np.ceil(values / step[:, None]), 0.0)
    rank = np.clip(est, 0, num_points).astype(np.int64)
    while True:
        down = (rank > 0) & (grid(rank - 1) >= values)
        up = (rank < num_points) & (grid(np.minimum(rank, num_points - 1)) < values)
        if not (down.any() or up.any()):
            return rank
        rank += up.astype(np.int64) - down.astype(np.int64)


def _resample_planes(
    x: np.ndarray, y: np.ndarray, num_points: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Resample polylines that all have V vertices, as GEOS's ``LineString.interpolate`` does.

    Args:
        x, y: (M, V) vertex coordinates, V >= 2.
        num_points: output points per polyline (>= 2).

    Returns:
        (M, num_points) x and y of the points at ``np.linspace(0, length, num_points)`` by arc length, and
        (M,) lengths.
    """
    m, v = x.shape
    dx, dy = np.diff(x, axis=1), np.diff(y, axis=1)
    seg = np.sqrt(dx * dx + dy * dy)  # GEOS's segment length
    cum = np.zeros((m, v))
    np.cumsum(seg, axis=1, out=cum[:, 1:])  # sequential, like GEOS's running total
    length = cum[:, -1]
    step = length / (num_points - 1)
    dist = np.arange(num_points) * step[:, None]  # np.linspace(0, length, num_points), row by row
    dist[:, -1] = length
    # GEOS walks the segments and stops at the first one whose end lies beyond the distance: its index is the
    # number of vertices after the first whose cumulative length is <= the distance (V - 1: the end point).
    rank = _first_at_least(cum[:, 1:], step, length, num_points)  # vertex t+1 counts for distances j >= rank
    hist = np.bincount((rank + (num_points + 1) * np.arange(m)[:, None]).ravel(), minlength=m * (num_points + 1))
    index = np.cumsum(hist.reshape(m, num_points + 1), axis=1)[:, :num_points]
    k = np.minimum(index, v - 2)
    flat = k + v * np.arange(m)[:, None]
    x0, x1 = x.ravel()[flat], x.ravel()[flat + 1]
    y0, y1 = y.ravel()[flat], y.ravel()[flat + 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = (dist - cum.ravel()[flat]) / seg.ravel()[k + (v - 1) * np.arange(m)[:, None]]
    at_end = index >= v - 1
    out = []
    for c0, c1, last in ((x0, x1, x[:, -1:]), (y0, y1, y[:, -1:])):
        c = np.where(frac >= 1.0, c1, (c1 - c0) * frac + c0)  # GEOS's pointAlongSegmentByFraction
        c = np.where(frac <= 0.0, c0, c)
        out.append(np.where(at_end, last, c))
    return out[0], out[1], length


def _resample_packed(
    vertices: np.ndarray, counts: np.ndarray, num_points: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Resample ragged polylines given as concatenated vertices.

    Args:
        vertices: (V_total, 2) vertices of all polylines.
        counts: (N,) vertices per polyline, each >= 2.
        num_points: output points per polyline.

    Returns:
        (N, num_points) x and y planes of the resampled points, and (N,) polyline lengths.
    """
    n = counts.shape[0]
    x, y, length = np.empty((n, num_points)), np.empty((n, num_points)), np.empty(n)
    starts = np.cumsum(counts) - counts
    for v in np.unique(counts):
        group = np.flatnonzero(counts == v)
        block = max(1, _BLOCK_ELEMENTS // max(num_points, v))  # lines per block: temporaries stay in cache
        for s in range(0, group.shape[0], block):
            idx = group[s : s + block]
            take = starts[idx, None] + np.arange(v)
            x[idx], y[idx], length[idx] = _resample_planes(vertices[take, 0], vertices[take, 1], num_points)
    return x, y, length


def resample_polylines(polylines: Sequence[Any], num_points: int = NUM_POINTS) -> np.ndarray:
    """Resample polylines to ``num_points`` points evenly spaced by arc length.

    Identical (to float rounding) to shapely's ``[line.interpolate(d) for d in np.linspace(0, line.length,
    num_points)]``; a zero-length polyline becomes ``num_points`` copies of its first point.

    Args:
        polylines: N array-likes of shape (P_k, 2), P_k >= 2 (or one (N, P, 2) array).
        num_points: points per output polyline (>= 2).

    Returns:
        (N, num_points, 2) float64.
    """
    if num_points < 2:
        raise ValueError(f"num_points must be >= 2, got {num_points}")
    lines = [np.asarray(_to_numpy(p), dtype=np.float64) for p in polylines]
    for k, p in enumerate(lines):
        if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] < 2:
            raise ValueError(f"polyline {k}: shape {p.shape}, expected (P, 2) with P >= 2")
    if not lines:
        return np.zeros((0, num_points, 2))
    counts = np.array([len(p) for p in lines], dtype=np.int64)
    x, y, _ = _resample_packed(np.concatenate(lines), counts, num_points)
    return np.stack([x, y], axis=-1)


# ---------------------------------------------------------------------------------------- pair distances


def _pairs_by_group(group_a: np.ndarray, group_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """All index pairs (i, j) with ``group_a[i] == group_b[j]``.

    Args:
        group_a: (A,) group ids, any order.
        group_b: (B,) group ids, non-decreasing.

    Returns:
        (ia, ib), each (num_pairs,) int64: for each i in order, its j's in order.
    """
    lo = np.searchsorted(group_b, group_a, side="left")
    reps = np.searchsorted(group_b, group_a, side="right") - lo
    ia = np.repeat(np.arange(group_a.shape[0]), reps)
    first = np.cumsum(reps) - reps
    ib = np.arange(ia.shape[0]) - np.repeat(first - lo, reps)
    return ia, ib


def _mean_box_distance(x: np.ndarray, y: np.ndarray, box: np.ndarray) -> np.ndarray:
    """Mean distance of each line's points to a box: a lower bound of the mean distance to the nearest of any
    points the box encloses.

    Args:
        x, y: (M, P) points of M lines.
        box: (M, 4) one box per line (x_min, y_min, x_max, y_max).

    Returns:
        (M,) mean over the P points of the distance to the box.
    """
    gx = np.maximum(np.maximum(box[:, :1] - x, x - box[:, 2:3]), 0.0)
    gy = np.maximum(np.maximum(box[:, 1:2] - y, y - box[:, 3:4]), 0.0)
    return np.sqrt(gx * gx + gy * gy).mean(axis=1)


def _chamfer_block(
    ax: np.ndarray, ay: np.ndarray, bx: np.ndarray, by: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact Chamfer distance of a block of pairs, plus what the buffer test needs.

    Args:
        ax, ay, bx, by: (M, P) the two lines of each pair.

    Returns:
        chamfer: (M,) (mean_i min_j |a_i - b_j| + mean_j min_i |a_i - b_j|) / 2, as MapTR computes it.
        near_a: (3, M, P) squared distances of each a_i to the nearest b_j, to b_0 and to b_{P-1}.
        near_b: (3, M, P) the same for each b_j with respect to a.
    """
    d2 = ax[:, :, None] - bx[:, None, :]  # (M, P, P), a index first
    d2 *= d2
    dy = ay[:, :, None] - by[:, None, :]
    dy *= dy
    d2 += dy
    row, col = d2.min(axis=2), d2.min(axis=1)
    chamfer = 0.5 * (np.sqrt(row).mean(axis=1) + np.sqrt(col).mean(axis=1))
    near_a = np.stack([row, d2[:, :, 0], d2[:, :, -1]])
    near_b = np.stack([col, d2[:, 0, :], d2[:, -1, :]])
    return chamfer, near_a, near_b


def _far_from_ends(x: np.ndarray, y: np.ndarray, radius: float) -> np.ndarray:
    """(M, P) points -> (M, P) bool: the point is farther than ``radius`` from both endpoints of its line."""
    d0 = (x - x[:, :1]) ** 2 + (y - y[:, :1]) ** 2
    d1 = (x - x[:, -1:]) ** 2 + (y - y[:, -1:]) ** 2
    return np.minimum(d0, d1) > radius * radius


def _certainly_overlapping(
    near_a: np.ndarray, near_b: np.ndarray, far_a: np.ndarray, far_b: np.ndarray, width: float
) -> np.ndarray:
    """Pairs whose buffers certainly intersect, so that GEOS need not be asked.

    A point of line A lies in A's own buffer, and in B's buffer when it is within ``0.975 * width`` of B's
    points with both of B's endpoints (and A's) more than ``1.25 * width`` away: only near its flat end caps
    does a GEOS line buffer miss points that close to the line (the caps can cut the body of a curled line,
    and GEOS simplifies the input by width/100). Such a point lies in both buffers. The margins were checked
    against GEOS on millions of points of smooth, noisy, zig-zag, hairpin, spiral, self-crossing and closed
    lines; every pair this test does not settle is gated by GEOS.

    Args:
        near_a, near_b: (3, M, P) from :func:`_chamfer_block`.
        far_a, far_b: (M, P) bool, points farther than ``1.25 * width`` from their own line's endpoints.
        width: the buffer width.

    Returns:
        (M,) bool.
    """
    inner2 = (width * 0.975) ** 2
    ends2 = (width * 1.25) ** 2

    def inside(near: np.ndarray, far: np.ndarray) -> np.ndarray:
        return ((near[0] <= inner2) & (near[1] > ends2) & (near[2] > ends2) & far).any(axis=1)

    return inside(near_a, far_a) | inside(near_b, far_b)


def _linestrings(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return shapely.linestrings(np.stack([x, y], axis=-1))


def _buffers_intersect(
    a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray], ia: np.ndarray, ib: np.ndarray,
    width: float,
) -> np.ndarray:
    """GEOS gate of pairs, as MapTR computes it.

    Args:
        a, b: (x, y) planes (N_a, P), (N_b, P) of the resampled lines.
        ia, ib: (M,) pair indices into them.
        width: buffer width.

    Returns:
        (M,) bool, ``buffer(a, width, flat caps, mitre joins)`` intersects ``buffer(b, ...)``.
    """
    if ia.size == 0:
        return np.zeros(0, dtype=bool)
    ua, ra = np.unique(ia, return_inverse=True)
    ub, rb = np.unique(ib, return_inverse=True)
    style = {"cap_style": "flat", "join_style": "mitre"}
    buf_a = shapely.buffer(_linestrings(a[0][ua], a[1][ua]), width, **style)
    buf_b = shapely.buffer(_linestrings(b[0][ub], b[1][ub]), width, **style)
    shapely.prepare(buf_a)
    return shapely.intersects(buf_a[ra], buf_b[rb])


def _close_pairs(
    pred: tuple[np.ndarray, np.ndarray],
    gt: tuple[np.ndarray, np.ndarray],
    ip: np.ndarray,
    ig: np.ndarray,
    max_dist: float,
    width: float,
    gate: str,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Scores of the candidate pairs that can match at some threshold.

    Args:
        pred, gt: (x, y) planes (N_p, P), (N_g, P) of resampled, non-degenerate lines.
        ip, ig: (M,) candidate pairs (same sample and class).
        max_dist: the largest threshold; pairs with a larger Chamfer distance are dropped.
        width: buffer width.
        gate: ``"fast"`` or ``"geos"``.

    Returns:
        (ip, ig, score) of the pairs with Chamfer distance <= max_dist whose buffers intersect; score = -chamfer.
    """
    (px, py), (gx, gy) = pred, gt
    limit = max_dist + _SLACK
    # 1. bounding-box gap (the Chamfer distance is at least the smallest point distance)
    box_p = np.stack([px.min(1), py.min(1), px.max(1), py.max(1)], axis=1)
    box_g = np.stack([gx.min(1), gy.min(1), gx.max(1), gy.max(1)], axis=1)
    lo = np.maximum(box_p[ip, :2], box_g[ig, :2])
    hi = np.minimum(box_p[ip, 2:], box_g[ig, 2:])
    gap = np.maximum(lo - hi, 0.0)
    keep = (gap * gap).sum(axis=1) <= limit * limit
    ip, ig = ip[keep], ig[keep]
    # 2. mean distances of each line's points to the other's box (<= the mean nearest-point distances)
    keep = np.zeros(ip.shape[0], dtype=bool)
    for s in range(0, ip.shape[0], 4096):
        a, b = ip[s : s + 4096], ig[s : s + 4096]
        bound = _mean_box_distance(px[a], py[a], box_g[b]) + _mean_box_distance(gx[b], gy[b], box_p[a])
        keep[s : s + 4096] = 0.5 * bound <= limit
    ip, ig = ip[keep], ig[keep]
    # 3. exact distances, and the cheap buffer test
    chamfer = np.empty(ip.shape[0])
    certain = np.zeros(ip.shape[0], dtype=bool)
    for s in range(0, ip.shape[0], _CHUNK_PAIRS):
        a, b = ip[s : s + _CHUNK_PAIRS], ig[s : s + _CHUNK_PAIRS]
        ax, ay, bx, by = px[a], py[a], gx[b], gy[b]
        chamfer[s : s + _CHUNK_PAIRS], near_a, near_b = _chamfer_block(ax, ay, bx, by)
        if gate == "fast":
            far_a, far_b = _far_from_ends(ax, ay, 1.25 * width), _far_from_ends(bx, by, 1.25 * width)
            certain[s : s + _CHUNK_PAIRS] = _certainly_overlapping(near_a, near_b, far_a, far_b, width)
    keep = chamfer <= max_dist
    ip, ig, chamfer, certain = ip[keep], ig[keep], chamfer[keep], certain[keep]
    # 4. GEOS for the close pairs the cheap test did not settle
    gated = certain.copy()
    ask = ~certain
    gated[ask] = _buffers_intersect(pred, gt, ip[ask], ig[ask], width)
    return ip[gated], ig[gated], -chamfer[gated]


def score_matrix(
    pred_pts: Sequence[Any],
    gt_pts: Sequence[Any],
    num_points: int = NUM_POINTS,
    buffer_width: float = BUFFER_WIDTH,
) -> np.ndarray:
    """MapTR's score matrix of one sample and class (every pair, no pruning): for inspection and tests.

    Args:
        pred_pts: N_p polylines (P_k, 2), P_k >= 2, metres.
        gt_pts: N_g polylines (P_k, 2), P_k >= 2, metres.
        num_points: resampling points.
        buffer_width: buffer width in metres.

    Returns:
        (N_p, N_g) float64: -Chamfer distance where the buffers intersect, -100 elsewhere.
    """
    pred = resample_polylines(pred_pts, num_points)
    gt = resample_polylines(gt_pts, num_points)
    out = np.full((pred.shape[0], gt.shape[0]), UNMATCHED_SCORE)
    if out.size == 0:
        return out
    ip, ig = np.divmod(np.arange(out.size), gt.shape[0])
    p, g = (pred[..., 0], pred[..., 1]), (gt[..., 0], gt[..., 1])
    chamfer = np.concatenate(
        [
            _chamfer_block(p[0][ip[s : s + 32]], p[1][ip[s : s + 32]], g[0][ig[s : s + 32]], g[1][ig[s : s + 32]])[0]
            for s in range(0, ip.size, 32)
        ]
    )
    gated = _buffers_intersect(p, g, ip, ig, buffer_width)
    out[ip[gated], ig[gated]] = -chamfer[gated]
    return out


# ----------------------------------------------------------------------------------------------- matching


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


def _ap_from_tp(tp_sorted: np.ndarray, num_gts: int) -> tuple[float, float]:
    """(D,) bool TP flags in descending confidence -> (AP, final recall), with MapTR's float32 epsilon."""
    eps = np.finfo(np.float32).eps
    tp = np.cumsum(tp_sorted, dtype=np.float64)
    fp = np.cumsum(~tp_sorted, dtype=np.float64)
    recall = tp / max(num_gts, eps)
    precision = tp / np.maximum(tp + fp, eps)
    return average_precision(recall, precision), float(recall[-1]) if recall.size else 0.0


def _best_gt(ip: np.ndarray, ig: np.ndarray, score: np.ndarray, num_pred: int) -> tuple[np.ndarray, np.ndarray]:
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


def _true_positives(order: np.ndarray, best: np.ndarray, arg: np.ndarray, threshold: float) -> np.ndarray:
    """Greedy matching of every sample at once.

    Args:
        order: (N,) predictions in descending confidence (stable).
        best, arg: (N,) best score and best GT (global index) of each prediction.
        threshold: Chamfer threshold in metres.

    Returns:
        (N,) bool TP flags (indexed like ``best``): a prediction is TP when its best score is >= -threshold
        and no higher-ranked eligible prediction took the same GT -- MapTR's loop, since a prediction never
        takes a second choice.
    """
    tp = np.zeros(best.shape[0], dtype=bool)
    ranked = order[best[order] >= -threshold]
    _, first = np.unique(arg[ranked], return_index=True)
    tp[ranked[first]] = True
    return tp


# --------------------------------------------------------------------------------------------- evaluate


def _check_thresholds(thresholds: Sequence[float]) -> tuple[float, ...]:
    thr = tuple(float(t) for t in thresholds)
    if not thr or any(not (0.0 < t < -UNMATCHED_SCORE) for t in thr):
        raise ValueError(f"thresholds must be non-empty and in (0, 100) metres, got {thresholds}")
    return thr


def _has_length(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """(N, P) planes -> (N,) bool: not all points coincide (a zero-length line has an empty buffer: it never
    matches, but still counts as a GT or a false positive)."""
    return ~((x == x[:, :1]) & (y == y[:, :1])).all(axis=1)


def _score_all(
    preds: InstanceSet,
    gts: InstanceSet,
    pred_pts: tuple[np.ndarray, np.ndarray],
    gt_pts: tuple[np.ndarray, np.ndarray],
    pred_ok: np.ndarray,
    gt_ok: np.ndarray,
    num_classes: int,
    max_dist: float,
    width: float,
    gate: str,
) -> tuple[np.ndarray, np.ndarray]:
    """Best GT of every prediction, in blocks of samples.

    Returns:
        best: (N_p,) best score (-inf when no GT can match it at any threshold); arg: (N_p,) global GT index.
    """
    best = np.full(len(preds), -np.inf)
    arg = np.full(len(preds), -1, dtype=np.int64)
    group_p = preds.sample * num_classes + preds.labels
    group_g = gts.sample * num_classes + gts.labels
    for s0 in range(0, max(preds.num_samples, 1), _CHUNK_SAMPLES):
        s1 = s0 + _CHUNK_SAMPLES
        p_lo, p_hi = np.searchsorted(preds.sample, [s0, s1])
        g_lo, g_hi = np.searchsorted(gts.sample, [s0, s1])
        p_idx = p_lo + np.flatnonzero(pred_ok[p_lo:p_hi])
        g_idx = g_lo + np.flatnonzero(gt_ok[g_lo:g_hi])
        g_idx = g_idx[np.argsort(group_g[g_idx], kind="stable")]
        ip, ig = _pairs_by_group(group_p[p_idx], group_g[g_idx])
        if ip.size == 0:
            continue
        pred = (pred_pts[0][p_idx], pred_pts[1][p_idx])
        gt = (gt_pts[0][g_idx], gt_pts[1][g_idx])
        ip, ig, score = _close_pairs(pred, gt, ip, ig, max_dist, width, gate)
        b, a = _best_gt(ip, g_idx[ig], score, p_idx.shape[0])
        best[p_idx], arg[p_idx] = b, a
    return best, arg


def evaluate(
    predictions: Sequence[Mapping[str, Any]],
    ground_truth: Sequence[Mapping[str, Any]],
    class_names: Sequence[str] = DEFAULT_CLASS_NAMES,
    thresholds: Sequence[float] = DEFAULT_THRESHOLDS,
    *,
    num_points: int = NUM_POINTS,
    buffer_width: float = BUFFER_WIDTH,
    gate: str = "fast",
) -> dict[str, Any]:
    """MapTR's Chamfer AP of a data set.

    Args:
        predictions: one dict per sample: ``pts`` (K polylines (P_k, 2) in metres, or a (K, P, 2) array),
            ``labels`` (K,) int in ``[0, len(class_names))``, ``scores`` (K,) float.
        ground_truth: one dict per sample, same order: ``pts`` and ``labels``.
        class_names: class index -> name.
        thresholds: Chamfer thresholds in metres, each in (0, 100).
        num_points: resampling points per polyline (MapTR: 100).
        buffer_width: gating buffer width in metres (MapTR: 2).
        gate: ``"fast"`` (settle obviously overlapping buffers without GEOS) or ``"geos"`` (GEOS buffers for
            every pair that can match); both give MapTR's result.

    Returns:
        dict with ``mAP`` (float), ``AP`` {class: float}, ``AP_thr`` {class: {threshold: float}}, ``mAP_thr``
        {threshold: float}, ``recall`` {class: {threshold: final recall}}, ``num_gts`` {class: int},
        ``num_preds`` {class: int}, ``thresholds`` (list) and ``class_names`` (list). APs are fractions; a
        class without GT has AP 0 and is left out of mAP (mAP is 0 when no class has GT).

    Raises:
        ValueError: malformed input (the message names the sample), mismatched lengths, bad thresholds.
    """
    names = tuple(class_names)
    thr = _check_thresholds(thresholds)
    if gate not in ("fast", "geos"):
        raise ValueError(f"gate must be 'fast' or 'geos', got {gate!r}")
    if num_points < 2 or not buffer_width > 0:
        raise ValueError(f"need num_points >= 2 and buffer_width > 0, got {num_points}, {buffer_width}")
    preds = pack_samples(predictions, len(names), "predictions")
    gts = pack_samples(ground_truth, len(names), "ground_truth")
    if preds.num_samples != gts.num_samples:
        raise ValueError(f"{preds.num_samples} prediction samples but {gts.num_samples} ground-truth samples")

    pred_pts = _resample_packed(preds.vertices, preds.counts, num_points)[:2]
    gt_pts = _resample_packed(gts.vertices, gts.counts, num_points)[:2]
    pred_ok, gt_ok = _has_length(*pred_pts), _has_length(*gt_pts)
    best, arg = _score_all(preds, gts, pred_pts, gt_pts, pred_ok, gt_ok, len(names), max(thr), buffer_width, gate)

    order = np.argsort(-preds.scores, kind="stable")
    result: dict[str, Any] = {"mAP": 0.0, "AP": {}, "AP_thr": {}, "mAP_thr": {}, "recall": {}}
    result.update(num_gts={}, num_preds={}, thresholds=list(thr), class_names=list(names))
    tp_by_thr = [_true_positives(order, best, arg, t) for t in thr]
    for c, name in enumerate(names):
        ranked = order[preds.labels[order] == c]
        num_gts = int(np.count_nonzero(gts.labels == c))
        aps, recalls = zip(*(_ap_from_tp(tp[ranked], num_gts) for tp in tp_by_thr))
        result["AP_thr"][name] = dict(zip(thr, aps))
        result["recall"][name] = dict(zip(thr, recalls))
        result["AP"][name] = float(np.mean(aps))
        result["num_gts"][name] = num_gts
        result["num_preds"][name] = int(ranked.shape[0])
    evaluated = [n for n in names if result["num_gts"][n] > 0]
    for t in thr:
        result["mAP_thr"][t] = float(np.mean([result["AP_thr"][n][t] for n in evaluated])) if evaluated else 0.0
    result["mAP"] = float(np.mean([result["AP"][n] for n in evaluated])) if evaluated else 0.0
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
    lg = np.asarray(_to_numpy(logits), dtype=np.float64)
    pt = np.asarray(_to_numpy(points), dtype=np.float64)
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
