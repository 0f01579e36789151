"""Depth targets of any source (rendered or LiDAR): the minimum depth per ``stride x stride`` image patch
(BEVDepth's rule), float16, capped at :data:`MAX_DEPTH`, 0 where nothing lands.

Depths are camera-frame z (along the optical axis, metres). Pixel ``(u, v)`` has its centre at integer
coordinates and lies in cell ``(v // stride, u // stride)``. SynthRoad (``data/synthroad/depth.py``) and the
real-data readers (``data/real/lidar.py``) both pool with these functions, so batching and the depth loss take
either unchanged.
"""

from __future__ import annotations

import numpy as np

__all__ = ["DEPTH_STRIDE", "MAX_DEPTH", "min_pool_depth", "scatter_min_depth", "to_target"]

#: image pixels per side of a depth-target cell: an item's ``depth`` is the minimum depth per 8 x 8 patch
DEPTH_STRIDE = 8
#: depth targets are capped here (metres; the ground near the horizon, within float16's range)
MAX_DEPTH = 1000.0


def scatter_min_depth(
    pooled: np.ndarray, u: np.ndarray, v: np.ndarray, depth: np.ndarray, stride: int
) -> np.ndarray:
    """Lower each cell of ``pooled`` (h_d, w_d) float32 in place (and return it) to the smallest ``depth``
    (P,) landing in it: sample ``k`` at pixel column ``u[k]`` and row ``v[k]`` (P,) int, inside the image
    (``0 <= u < w_d * stride``, ``0 <= v < h_d * stride``), lies in cell ``(v // stride, u // stride)``."""
    if pooled.ndim != 2 or pooled.dtype != np.float32 or not pooled.flags.c_contiguous:
        raise ValueError(f"scatter_min_depth: pooled must be contiguous 2-D float32, got {pooled.shape}")
    hd, wd = pooled.shape
    u, v = np.asarray(u, dtype=np.int64), np.asarray(v, dtype=np.int64)
    if u.shape != v.shape or u.shape != np.shape(depth):
        raise ValueError(f"scatter_min_depth: u, v, depth must share one shape, got {u.shape}, {v.shape}")
    if u.size and (u.min() < 0 or v.min() < 0 or u.max() >= wd * stride or v.max() >= hd * stride):
        raise ValueError(f"scatter_min_depth: pixels outside the {hd} x {wd} cells of stride {stride}")
    cell = (v // stride) * wd + u // stride
    np.minimum.at(pooled.reshape(-1), cell, np.asarray(depth, dtype=np.float32))
    return pooled


def min_pool_depth(depth: np.ndarray, stride: int) -> np.ndarray:
    """The minimum valid (finite, > 0) depth in each ``stride x stride`` patch of ``depth`` (N, H, W):
    (N, ceil(H / s), ceil(W / s)) float32, inf where a patch holds none (the last patches of a side that is
    not a multiple of ``stride`` are partial)."""
    if depth.ndim != 3:
        raise ValueError(f"min_pool_depth: depth must be (N, H, W), got {depth.shape}")
    if isinstance(stride, bool) or int(stride) != stride or stride < 1:
        raise ValueError(f"min_pool_depth: stride must be an integer >= 1, got {stride!r}")
    n, h, w = depth.shape
    s = int(stride)
    hd, wd = -(-h // s), -(-w // s)
    pad = np.full((n, hd * s, wd * s), np.inf, dtype=np.float32)
    with np.errstate(invalid="ignore"):
        pad[:, :h, :w] = np.where(depth > 0, depth, np.inf)
    return pad.reshape(n, hd, s, wd, s).min(axis=(2, 4))


def to_target(pooled: np.ndarray) -> np.ndarray:
    """Pooled depths (inf: none) as targets: float16, capped at :data:`MAX_DEPTH`, 0 where none."""
    return np.where(np.isfinite(pooled), np.minimum(pooled, MAX_DEPTH), 0.0).astype(np.float16)
