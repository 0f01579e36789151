"""Training targets for the map heads: fixed-size resampled GT vectors, their permutation sets, BEV masks.

MapTR's permutation-equivalent modelling: a polyline of ``P`` points is the same map element read in either
direction (2 permutations); a closed ring (first point == last point within ``1e-3`` m) is the same element
from any start point in either direction: ``P - 1`` cyclic shifts of its ``P - 1`` distinct points (the ring
is re-closed) times 2 directions = ``2 (P - 1)`` permutations (38 for ``P = 20``). Sets are padded to the
largest ``S`` of the sample with invalid entries (``perm_valid`` False, points copied from permutation 0).

Points are resampled uniformly by arc length (numpy) and normalised to the window with
:meth:`BevGrid.metric_to_normalized` (targets outside the window fall outside [0, 1]; they are not clipped).
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np
import torch

from safemap_geo.geometry import BevGrid

__all__ = ["build_targets", "is_closed", "permutation_set", "rasterize_polylines", "resample_polyline"]

CLOSED_TOL = 1e-3  # metres


def _as_polyline(pts: np.ndarray, where: str) -> np.ndarray:
    arr = np.asarray(pts, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] < 2:
        raise ValueError(f"{where}: a polyline must have shape (P, 2) with P >= 2, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{where}: polyline contains NaN or inf")
    return arr


def is_closed(pts: np.ndarray, tol: float = CLOSED_TOL) -> bool:
    """Whether a polyline (P, 2) is a closed ring: first and last points within ``tol`` metres, P >= 4."""
    arr = np.asarray(pts)
    return arr.shape[0] >= 4 and float(np.linalg.norm(arr[0] - arr[-1])) <= tol


def resample_polyline(pts: np.ndarray, num: int = 20) -> np.ndarray:
    """``num`` points (num, 2) spaced uniformly by arc length from the first to the last point of ``pts``
    (P, 2).

    Both end points are kept (a closed ring stays closed). A zero-length polyline gives ``num`` copies of its
    first point.
    """
    arr = _as_polyline(pts, "resample_polyline")
    if num < 2:
        raise ValueError(f"resample_polyline: num must be >= 2, got {num}")
    seg = np.linalg.norm(np.diff(arr, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    if cum[-1] <= 0.0:
        return np.repeat(arr[:1], num, axis=0)
    s = np.linspace(0.0, cum[-1], num)
    return np.stack([np.interp(s, cum, arr[:, 0]), np.interp(s, cum, arr[:, 1])], axis=1)


def permutation_set(pts: np.ndarray, closed: bool | None = None) -> np.ndarray:
    """Every equivalent ordering (S, P, 2) of a resampled vector ``pts`` (P, 2).

    Polyline: ``[pts, pts[::-1]]`` (S = 2). Closed ring (``closed`` None: decided by :func:`is_closed`): the
    ``P - 1`` cyclic shifts of ``pts[:-1]``, each re-closed, then the same for the reversed ring (S = 2 (P -
    1)). Permutation 0 is always ``pts`` itself.
    """
    arr = np.asarray(pts)
    if closed is None:
        closed = is_closed(arr)
    if not closed:
        return np.stack([arr, arr[::-1]])
    ring = arr[:-1]
    out = []
    for r in (ring, ring[::-1]):
        for shift in range(len(ring)):
            rolled = np.roll(r, -shift, axis=0)
            out.append(np.concatenate([rolled, rolled[:1]], axis=0))
    return np.stack(out)


def rasterize_polylines(
    polylines: Sequence[np.ndarray],
    labels: Sequence[int],
    grid: BevGrid,
    num_classes: int = 3,
    thickness: int = 1,
) -> np.ndarray:
    """Draw metric polylines into a per-class BEV mask (num_classes, Hb, Wb) float32 (1 on the lines).

    Rows and columns follow ``grid`` (row 0 = front edge, column 0 = left edge); drawn with ``cv2.polylines``
    (8-connected, ``thickness`` pixels) at sub-pixel precision (4 fractional bits).
    """
    hb, wb = grid.shape
    out = np.zeros((num_classes, hb, wb), dtype=np.uint8)
    for pts, label in zip(polylines, labels):
        label = int(label)
        if not 0 <= label < num_classes:
            raise ValueError(f"rasterize_polylines: label {label} outside [0, {num_classes})")
        rc = grid.metric_to_cell(torch.as_tensor(np.asarray(pts, dtype=np.float64))).numpy()
        xy = np.round(rc[:, ::-1] * 16.0).astype(np.int32)  # cv2 wants (x=col, y=row), 4 fractional bits
        layer = np.ascontiguousarray(out[label])
        cv2.polylines(
            layer, [xy.reshape(-1, 1, 2)], False, 1, thickness=thickness, lineType=cv2.LINE_8, shift=4
        )
        out[label] = layer
    return out.astype(np.float32)


def build_targets(
    gt_pts: Sequence[Sequence[np.ndarray]],
    gt_labels: Sequence[torch.Tensor],
    grid: BevGrid,
    num_pts: int = 20,
    device: torch.device | str | None = None,
    num_classes: int = 3,
) -> list[dict[str, torch.Tensor]]:
    """Per-sample training targets from the collated GT vectors.

    Args:
        gt_pts: B lists of K_b metric polylines (P_k, 2) (ego (x, y), metres), as ``collate_samples`` gives.
        gt_labels: B label tensors (K_b,) int64 in [0, num_classes).
        grid: the map window / BEV raster (normalisation and ``seg``).
        num_pts: P points per resampled vector.
        device: device of the returned tensors (default CPU).
        num_classes: C, for the label check and ``seg``.

    Returns:
        B dicts with ``labels`` (K,) long, ``points`` (K, P, 2) float32 normalised (permutation 0),
        ``perms`` (K, S, P, 2) float32 normalised, ``perm_valid`` (K, S) bool (S = 2, or 2 (P - 1) when the
        sample has a closed ring; S = 2 when K = 0), and ``seg`` (C, Hb, Wb) float32 BEV line masks of the
        original polylines (for the auxiliary segmentation loss).
    """
    if len(gt_pts) != len(gt_labels):
        raise ValueError(f"build_targets: {len(gt_pts)} samples of gt_pts but {len(gt_labels)} of gt_labels")
    out = []
    for b, (polys, labels) in enumerate(zip(gt_pts, gt_labels)):
        labels = torch.as_tensor(labels).long().reshape(-1)
        if len(polys) != labels.numel():
            raise ValueError(
                f"build_targets: sample {b} has {len(polys)} polylines but {labels.numel()} labels"
            )
        if labels.numel() and not bool(((labels >= 0) & (labels < num_classes)).all()):
            raise ValueError(
                f"build_targets: sample {b} has labels outside [0, {num_classes}): {labels.tolist()}"
            )
        polys = [_as_polyline(p, f"build_targets: sample {b} polyline {k}") for k, p in enumerate(polys)]
        sets = [permutation_set(resample_polyline(p, num_pts), closed=is_closed(p)) for p in polys]
        s_max = max([len(s) for s in sets], default=2)
        perms = np.zeros((len(sets), s_max, num_pts, 2))
        valid = np.zeros((len(sets), s_max), dtype=bool)
        for k, s in enumerate(sets):
            perms[k] = s[0]
            perms[k, : len(s)] = s
            valid[k, : len(s)] = True
        perms_n = grid.metric_to_normalized(torch.as_tensor(perms)).float()
        seg = rasterize_polylines(polys, labels.tolist(), grid, num_classes)
        out.append(
            {
                "labels": labels.to(device),
                "points": perms_n[:, 0].contiguous().to(device),
                "perms": perms_n.to(device),
                "perm_valid": torch.as_tensor(valid).to(device),
                "seg": torch.from_numpy(seg).to(device),
            }
        )
    return out
