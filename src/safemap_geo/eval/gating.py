"""Gating and pruning of prediction/ground-truth pairs for MapTR's Chamfer AP.

A pair of the same class and sample is *gated*: it gets a score only when the ``BUFFER_WIDTH`` = 2 m buffers
(flat caps, mitre joins) of the two resampled lines intersect, otherwise its score is ``UNMATCHED_SCORE``
(-100, it can never match); the score is the negated Chamfer distance of the resampled points.

Speed: a pair can only ever match if its Chamfer distance is <= max(thresholds); a pair farther apart can be
given -100 whatever its gate without changing any TP/FP. So candidate pairs are pruned with exact lower
bounds of the Chamfer distance (bounding-box gap, then mean distance to the other line's box), the survivors
get exact distances in batched numpy, and only the pairs that end up close are gated. A close pair with a
point of one line within ``0.975 * buffer_width`` of the other line and far from every endpoint is certainly
inside both buffers (:func:`certainly_overlapping`: a geometric argument, with safety margins checked against
GEOS); every other close pair is gated with GEOS buffers (:func:`buffers_intersect`) exactly as MapTR does.

Lines are (x, y) coordinate planes of shape (N, P), see :mod:`~safemap_geo.eval.resample`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import shapely

from .resample import NUM_POINTS, resample_polylines

__all__ = [
    "BOX_CHUNK_PAIRS",
    "BUFFER_WIDTH",
    "CHUNK_PAIRS",
    "SLACK",
    "UNMATCHED_SCORE",
    "buffers_intersect",
    "certainly_overlapping",
    "chamfer_block",
    "close_pairs",
    "far_from_ends",
    "pairs_by_group",
    "score_matrix",
]

BUFFER_WIDTH = 2.0  # MapTR's gating buffer width in metres
UNMATCHED_SCORE = -100.0  # MapTR's score of a pair whose buffers do not intersect

SLACK = 1e-9  # metres; lower bounds prune only when they exceed the largest threshold by this much
CHUNK_PAIRS = 32  # pairs per exact-distance block: (32, 100, 100) float64 = 2.6 MB, stays in cache
BOX_CHUNK_PAIRS = 4096  # pairs per block of the point-to-box lower bound (temporaries of 4096 x 100 float64)


def pairs_by_group(group_a: np.ndarray, group_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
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


def chamfer_block(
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


def far_from_ends(x: np.ndarray, y: np.ndarray, radius: float) -> np.ndarray:
    """(M, P) points -> (M, P) bool: the point is farther than ``radius`` from both endpoints of its line."""
    d0 = (x - x[:, :1]) ** 2 + (y - y[:, :1]) ** 2
    d1 = (x - x[:, -1:]) ** 2 + (y - y[:, -1:]) ** 2
    return np.minimum(d0, d1) > radius * radius


def certainly_overlapping(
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
        near_a, near_b: (3, M, P) from :func:`chamfer_block`.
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


def buffers_intersect(
    a: tuple[np.ndarray, np.ndarray],
    b: tuple[np.ndarray, np.ndarray],
    ia: np.ndarray,
    ib: np.ndarray,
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


def close_pairs(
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
        (ip, ig, score) of the pairs with Chamfer distance <= max_dist whose buffers intersect; score =
        -chamfer.
    """
    (px, py), (gx, gy) = pred, gt
    limit = max_dist + SLACK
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
    for s in range(0, ip.shape[0], BOX_CHUNK_PAIRS):
        a, b = ip[s : s + BOX_CHUNK_PAIRS], ig[s : s + BOX_CHUNK_PAIRS]
        bound = _mean_box_distance(px[a], py[a], box_g[b]) + _mean_box_distance(gx[b], gy[b], box_p[a])
        keep[s : s + BOX_CHUNK_PAIRS] = 0.5 * bound <= limit
    ip, ig = ip[keep], ig[keep]
    # 3. exact distances, and the cheap buffer test
    chamfer = np.empty(ip.shape[0])
    certain = np.zeros(ip.shape[0], dtype=bool)
    for s in range(0, ip.shape[0], CHUNK_PAIRS):
        a, b = ip[s : s + CHUNK_PAIRS], ig[s : s + CHUNK_PAIRS]
        ax, ay, bx, by = px[a], py[a], gx[b], gy[b]
        chamfer[s : s + CHUNK_PAIRS], near_a, near_b = chamfer_block(ax, ay, bx, by)
        if gate == "fast":
            far_a, far_b = far_from_ends(ax, ay, 1.25 * width), far_from_ends(bx, by, 1.25 * width)
            certain[s : s + CHUNK_PAIRS] = certainly_overlapping(near_a, near_b, far_a, far_b, width)
    keep = chamfer <= max_dist
    ip, ig, chamfer, certain = ip[keep], ig[keep], chamfer[keep], certain[keep]
    # 4. GEOS for the close pairs the cheap test did not settle
    gated = certain.copy()
    ask = ~certain
    gated[ask] = buffers_intersect(pred, gt, ip[ask], ig[ask], width)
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
    blocks = [(ip[s : s + CHUNK_PAIRS], ig[s : s + CHUNK_PAIRS]) for s in range(0, ip.size, CHUNK_PAIRS)]
    chamfer = np.concatenate([chamfer_block(p[0][a], p[1][a], g[0][b], g[1][b])[0] for a, b in blocks])
    gated = buffers_intersect(p, g, ip, ig, buffer_width)
    out[ip[gated], ig[gated]] = -chamfer[gated]
    return out
