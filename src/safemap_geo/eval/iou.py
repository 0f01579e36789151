"""MapTRv2's IoU of two vectorized map elements: the areas of their buffered polylines.

Every polyline, predicted or GT and of every class (dividers, the closed outlines of ped crossings,
boundaries alike: MapTR keeps a crossing as its outline, not as a filled polygon), is resampled to 100 points
and buffered by ``IOU_BUFFER`` = 1 m on each side (flat caps, mitre joins), as MapTR's
``custom_polyline_score(metric='iou')`` does; the IoU of a pair is ``area(A & B) / area(A | B)`` of the two
buffers, 0 when they do not intersect. A zero-length line has an empty buffer and never matches.

Here ``area(A | B)`` is computed as ``area(A) + area(B) - area(A & B)`` (GEOS's union polygon differs from it
by float rounding only).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import shapely

from .resample import NUM_POINTS, resample_polylines

__all__ = ["IOU_BUFFER", "buffer_lines", "iou_matrix", "iou_pairs"]

IOU_BUFFER = 1.0  # metres on each side of the line: MapTR's linewidth for the 'iou' metric
_STYLE = {"cap_style": "flat", "join_style": "mitre"}


def buffer_lines(x: np.ndarray, y: np.ndarray, width: float = IOU_BUFFER) -> np.ndarray:
    """(N, P) coordinate planes -> (N,) shapely polygons: each line buffered by ``width`` (flat, mitre)."""
    return shapely.buffer(shapely.linestrings(np.stack([x, y], axis=-1)), width, **_STYLE)


def _boxes(x: np.ndarray, y: np.ndarray, width: float) -> np.ndarray:
    """(N, 4) boxes (x_min, y_min, x_max, y_max) that contain each line's buffer (mitre joins reach at most
    the mitre limit, 5, times ``width`` beyond the line)."""
    pad = 5.0 * width
    return np.stack([x.min(1) - pad, y.min(1) - pad, x.max(1) + pad, y.max(1) + pad], axis=1)


def iou_pairs(
    pred: tuple[np.ndarray, np.ndarray],
    gt: tuple[np.ndarray, np.ndarray],
    ip: np.ndarray,
    ig: np.ndarray,
    width: float = IOU_BUFFER,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """IoU of candidate pairs whose buffers overlap.

    Args:
        pred, gt: (x, y) planes (N_p, P), (N_g, P) of resampled, non-degenerate lines.
        ip, ig: (M,) candidate pairs (same sample and class).
        width: buffer width in metres on each side.

    Returns:
        (ip, ig, iou) of the pairs with IoU > 0.
    """
    (px, py), (gx, gy) = pred, gt
    box_p, box_g = _boxes(px, py, width), _boxes(gx, gy, width)
    lo = np.maximum(box_p[ip, :2], box_g[ig, :2])
    hi = np.minimum(box_p[ip, 2:], box_g[ig, 2:])
    keep = (lo <= hi).all(axis=1)
    ip, ig = ip[keep], ig[keep]
    if ip.size == 0:
        return ip, ig, np.zeros(0)
    up, rp = np.unique(ip, return_inverse=True)
    ug, rg = np.unique(ig, return_inverse=True)
    buf_p, buf_g = buffer_lines(px[up], py[up], width), buffer_lines(gx[ug], gy[ug], width)
    area_p, area_g = shapely.area(buf_p)[rp], shapely.area(buf_g)[rg]
    inter = shapely.area(shapely.intersection(buf_p[rp], buf_g[rg]))
    union = area_p + area_g - inter
    with np.errstate(divide="ignore", invalid="ignore"):
        iou = np.where(union > 0, inter / union, 0.0)
    keep = iou > 0
    return ip[keep], ig[keep], iou[keep]


def iou_matrix(
    pred_pts: Sequence[Any], gt_pts: Sequence[Any], num_points: int = NUM_POINTS, width: float = IOU_BUFFER
) -> np.ndarray:
    """IoU of every pair of one sample and class, for inspection and tests.

    Args:
        pred_pts: N_p polylines (P_k, 2), P_k >= 2, metres.
        gt_pts: N_g polylines (P_k, 2), P_k >= 2, metres.
        num_points: resampling points.
        width: buffer width in metres on each side.

    Returns:
        (N_p, N_g) float64 IoU in [0, 1].
    """
    pred = resample_polylines(pred_pts, num_points)
    gt = resample_polylines(gt_pts, num_points)
    out = np.zeros((pred.shape[0], gt.shape[0]))
    if out.size == 0:
        return out
    ip, ig = np.divmod(np.arange(out.size), gt.shape[0])
    ok_p = ~(pred == pred[:, :1]).all(axis=(1, 2))
    ok_g = ~(gt == gt[:, :1]).all(axis=(1, 2))
    sel = ok_p[ip] & ok_g[ig]
    a, b, v = iou_pairs((pred[..., 0], pred[..., 1]), (gt[..., 0], gt[..., 1]), ip[sel], ig[sel], width)
    out[a, b] = v
    return out
