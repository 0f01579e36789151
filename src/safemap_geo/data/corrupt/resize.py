"""The resizes between a camera's native image and the model's view that the corruptions model.

MapBench's loader resizes the corrupted native image with OpenCV's bilinear ``INTER_LINEAR``
(``mmcv.imresize``'s default): :func:`resize_bilinear`, whose per-axis taps and weights are
:func:`bilinear_taps`; :func:`bilinear_mix` is that resize given the native values at the taps. Images are
numpy ``(H, W[, C])``.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["resize_nearest", "native_view", "resize_area", "resize_bilinear", "bilinear_taps", "bilinear_mix"]


def resize_nearest(x: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Nearest-neighbour resize of (H, W[, C]) to ``size = (h, w)`` (upsampling to the native grid)."""
    h, w = size
    return x if x.shape[:2] == (h, w) else cv2.resize(x, (w, h), interpolation=cv2.INTER_NEAREST_EXACT)


def native_view(x: np.ndarray, size: tuple[int, int], iterations: int = 2) -> np.ndarray:
    """A view at the larger ``size = (H, W)`` whose loader resize (:func:`resize_bilinear`) back to
    ``x.shape[:2]`` is ``x``.

    Nearest-neighbour upsampling (pixel-centre aligned), then ``iterations`` back-projection steps (the
    upsampled residual ``x - resize_bilinear(u)`` added to ``u``). Where the ratio is at least 2 on both axes
    (900 x 1600 -> 128 x 352: 7.03 x 4.55) the 2 x 2 taps of every output pixel lie inside its own block, so
    the upsampling alone resizes back exactly. It stands in for the camera's native image when only the
    resized one exists.
    """
    u = resize_nearest(x, size)
    for _ in range(iterations):
        u = np.clip(u + resize_nearest(x - resize_bilinear(u, x.shape[:2]), size), 0.0, 1.0)
    return u.astype(x.dtype, copy=False)


def resize_area(x: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Pixel-area resize of (H, W[, C]) to ``size = (h, w)`` (bilinear when enlarging)."""
    h, w = size
    if x.shape[:2] == (h, w):
        return x
    down = h <= x.shape[0] and w <= x.shape[1]
    return cv2.resize(x, (w, h), interpolation=cv2.INTER_AREA if down else cv2.INTER_LINEAR)


def resize_bilinear(x: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """MapBench's loader resize of (H, W[, C]) to ``size = (h, w)``: OpenCV ``INTER_LINEAR``
    (``mmcv.imresize``'s default), the 2 x 2 taps of :func:`bilinear_taps`, no anti-aliasing."""
    h, w = size
    return x if x.shape[:2] == (h, w) else cv2.resize(x, (w, h), interpolation=cv2.INTER_LINEAR)


def bilinear_taps(n_in: int, n_out: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One axis of ``INTER_LINEAR`` from ``n_in`` to ``n_out`` samples: ``(i0, i1, f)``, each (n_out,).

    Output ``j`` is ``(1 - f) x[i0] + f x[i1]`` at the source position ``(j + 0.5) n_in / n_out - 0.5``,
    clamped to the first / last sample at the borders (OpenCV's rule).
    """
    if int(n_in) < 1 or int(n_out) < 1:
        raise ValueError(f"bilinear_taps: sizes must be >= 1, got n_in={n_in}, n_out={n_out}")
    pos = (np.arange(int(n_out)) + 0.5) * (int(n_in) / int(n_out)) - 0.5
    i0 = np.floor(pos).astype(np.int64)
    f = pos - i0
    f[i0 < 0] = 0.0
    i0 = np.maximum(i0, 0)
    last = i0 >= int(n_in) - 1
    f[last] = 0.0
    i0[last] = int(n_in) - 1
    return i0, np.minimum(i0 + 1, int(n_in) - 1), f


def bilinear_mix(taps: np.ndarray, native: tuple[int, int], size: tuple[int, int]) -> np.ndarray:
    """The loader's resize from ``native = (H, W)`` to ``size = (h, w)`` given the native values at the taps.

    Args:
        taps: (2, 2, h, w[, C]): ``taps[a, b]`` the native pixel at row tap ``a`` and column tap ``b``
            (:func:`bilinear_taps`) of each output pixel.

    Returns:
        (h, w[, C]) float32: ``sum_ab wy_a wx_b taps[a, b]``, with ``wy = (1 - fy, fy)`` and
        ``wx = (1 - fx, fx)``.
    """
    h, w = size
    if taps.shape[:4] != (2, 2, h, w):
        raise ValueError(f"bilinear_mix: taps must be (2, 2, {h}, {w}[, C]), got {taps.shape}")
    fy, fx = bilinear_taps(native[0], h)[2], bilinear_taps(native[1], w)[2]
    wy = np.stack([1.0 - fy, fy]).reshape(2, 1, h, 1)
    wx = np.stack([1.0 - fx, fx]).reshape(1, 2, 1, w)
    weights = (wy * wx).reshape(2, 2, h, w, *([1] * (taps.ndim - 4)))
    return (weights * taps).sum(axis=(0, 1)).astype(np.float32)
