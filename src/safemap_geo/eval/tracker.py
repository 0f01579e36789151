"""A post-hoc tracker for any model's map predictions: track ids from frame-to-frame matching.

For each frame after the first, the previous frame's predictions are warped into the current ego frame by
the ego motion and matched to the current ones by the Hungarian algorithm on their Chamfer distance (same
class only, both resampled to ``num_points`` points by arc length); a current prediction matched within
``max_distance`` metres inherits the previous one's track id, every other one starts a new track. Only
predictions scoring above ``score_threshold`` take part (the others get fresh ids), as C-mAP scores only
those (:mod:`~safemap_geo.eval.consistency`). Pure numpy/scipy on vectors and poses.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment

from .consistency import SCORE_THRESHOLD
from .io import to_numpy
from .resample import resample_polylines

__all__ = ["MAX_DISTANCE", "chamfer_matrix", "track_sequence", "warp_points"]

MAX_DISTANCE = 1.5  # metres: the largest of MapTR's Chamfer thresholds
_NUM_POINTS = 50


def warp_points(pts: np.ndarray, a_T_b: np.ndarray) -> np.ndarray:
    """(..., 2) ground points in frame B -> frame A, by the (4, 4) rigid transform ``a_T_b`` (z = 0)."""
    t = np.asarray(a_T_b, dtype=np.float64)
    if t.shape != (4, 4):
        raise ValueError(f"a pose must be a (4, 4) matrix, got shape {t.shape}")
    p = np.asarray(pts, dtype=np.float64)
    return p @ t[:2, :2].T + t[:2, 3]


def chamfer_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, P, 2) and (M, P, 2) resampled lines -> (N, M) symmetric Chamfer distances (mean of both ways)."""
    if a.shape[0] == 0 or b.shape[0] == 0:
        return np.zeros((a.shape[0], b.shape[0]))
    d = np.linalg.norm(a[:, None, :, None, :] - b[None, :, None, :, :], axis=-1)  # (N, M, P, P)
    return 0.5 * (d.min(axis=3).mean(axis=2) + d.min(axis=2).mean(axis=2))


def _frame(pred: Mapping[str, Any]) -> tuple[list[np.ndarray], np.ndarray, np.ndarray]:
    pts = [np.asarray(to_numpy(p), dtype=np.float64) for p in pred["pts"]]
    labels = np.asarray(to_numpy(pred["labels"])).reshape(-1).astype(np.int64)
    scores = np.asarray(to_numpy(pred["scores"]), dtype=np.float64).reshape(-1)
    if not (len(pts) == labels.shape[0] == scores.shape[0]):
        raise ValueError(
            f"a frame has {len(pts)} polylines, {labels.shape[0]} labels, {scores.shape[0]} scores"
        )
    return pts, labels, scores


def _match(
    prev_pts: np.ndarray, prev_lab: np.ndarray, cur_pts: np.ndarray, cur_lab: np.ndarray, limit: float
):
    """Hungarian pairs (i_prev, j_cur) of the same class within ``limit`` metres."""
    cost = chamfer_matrix(prev_pts, cur_pts)
    cost = np.where(prev_lab[:, None] == cur_lab[None, :], cost, np.inf)
    big = np.where(np.isfinite(cost), cost, 0.0).max(initial=0.0) + limit + 1.0
    rows, cols = linear_sum_assignment(np.where(np.isfinite(cost), cost, big))
    ok = cost[rows, cols] <= limit
    return rows[ok], cols[ok]


def track_sequence(
    frames: Sequence[Mapping[str, Any]],
    prev_T_curr: Sequence[Any],
    *,
    max_distance: float = MAX_DISTANCE,
    score_threshold: float = SCORE_THRESHOLD,
) -> list[np.ndarray]:
    """Track ids of the predictions of one sequence.

    Args:
        frames: F prediction dicts (``pts``, ``labels``, ``scores``) in time order, metres in each frame's ego
            frame.
        prev_T_curr: F (4, 4) transforms mapping frame f's ego coordinates into frame f-1's (entry 0 unused).
        max_distance: the largest Chamfer distance (m) of a continued track.
        score_threshold: predictions scoring at most this are not tracked (fresh ids).

    Returns:
        F arrays (K_f,) int64 of track ids, unique within the sequence for new tracks.
    """
    if len(prev_T_curr) != len(frames):
        raise ValueError(f"{len(prev_T_curr)} poses for {len(frames)} frames")
    if not max_distance > 0:
        raise ValueError(f"max_distance must be > 0 metres, got {max_distance}")
    out: list[np.ndarray] = []
    next_id = 0
    prev = None  # (resampled points (K, P, 2) in the previous frame, labels, ids) of the tracked predictions
    for f, frame in enumerate(frames):
        pts, labels, scores = _frame(frame)
        ids = np.arange(next_id, next_id + len(pts), dtype=np.int64)
        next_id += len(pts)
        live = np.flatnonzero((scores > score_threshold) & np.array([len(p) >= 2 for p in pts], dtype=bool))
        cur = (
            resample_polylines([pts[k] for k in live], _NUM_POINTS)
            if live.size
            else np.zeros((0, _NUM_POINTS, 2))
        )
        if prev is not None and live.size and prev[0].shape[0]:
            curr_T_prev = np.linalg.inv(np.asarray(to_numpy(prev_T_curr[f]), dtype=np.float64))
            i, j = _match(warp_points(prev[0], curr_T_prev), prev[1], cur, labels[live], float(max_distance))
            ids[live[j]] = prev[2][i]
        prev = (cur, labels[live], ids[live])
        out.append(ids)
    return out
