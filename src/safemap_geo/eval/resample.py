"""Resampling of polylines to evenly spaced points by arc length, exactly as GEOS's
``LineString.interpolate``.

MapTR's Chamfer AP (:mod:`~safemap_geo.eval.chamfer_ap`) resamples every polyline, predicted or ground truth,
to ``NUM_POINTS`` = 100 points at ``np.linspace(0, length, 100)``; this module does it for all lines at once
in numpy (to float rounding identical to shapely).

Internally a set of N lines of P points is kept as two contiguous (N, P) coordinate planes ``x`` and ``y``:
numpy's inner loops then run over points rather than over the 2 coordinates.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from .io import to_numpy

__all__ = ["BLOCK_ELEMENTS", "NUM_POINTS", "has_length", "resample_packed", "resample_polylines"]

NUM_POINTS = 100  # MapTR's points per resampled polyline
# elements per temporary array in blocked resampling (2 MB of float64): lines are resampled in blocks of
# BLOCK_ELEMENTS // max(num_points, vertices) so that the temporaries stay in cache
BLOCK_ELEMENTS = 1 << 18


def _first_at_least(values: np.ndarray, step: np.ndarray, length: np.ndarray, num_points: int) -> np.ndarray:
    """Rank of values in each row's distance grid ``g_j = j * step`` (j < num_points - 1),
    ``g_last = length``.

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
    hist = np.bincount(
        (rank + (num_points + 1) * np.arange(m)[:, None]).ravel(), minlength=m * (num_points + 1)
    )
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


def resample_packed(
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
        block = max(1, BLOCK_ELEMENTS // max(num_points, v))  # lines per block: temporaries stay in cache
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
    lines = [np.asarray(to_numpy(p), dtype=np.float64) for p in polylines]
    for k, p in enumerate(lines):
        if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] < 2:
            raise ValueError(f"polyline {k}: shape {p.shape}, expected (P, 2) with P >= 2")
    if not lines:
        return np.zeros((0, num_points, 2))
    counts = np.array([len(p) for p in lines], dtype=np.int64)
    x, y, _ = resample_packed(np.concatenate(lines), counts, num_points)
    return np.stack([x, y], axis=-1)


def has_length(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """(N, P) planes -> (N,) bool: not all points coincide (a zero-length line has an empty buffer: it never
    matches, but still counts as a GT or a false positive)."""
    return ~((x == x[:, :1]) & (y == y[:, :1])).all(axis=1)
