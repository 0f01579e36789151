"""The reference corruptions for the parity tests: the ``imagecorruptions`` package (dev dependency, imported
without its OpenCV dependency; two shims for what it expects of an older numpy / setuptools) and the low light
of MapBench's generator code (RoboBEV's ``LowLight``), written out here from its published definition."""

from __future__ import annotations

import sys
import types

import cv2
import numpy as np

if not hasattr(np, "float_"):  # imagecorruptions 1.1.2 allocates its plasma map with np.float_ (numpy < 2)
    np.float_ = np.float64
_shim = None
if "pkg_resources" not in sys.modules:  # imported for the frost images only; setuptools >= 81 dropped it
    try:
        import pkg_resources  # noqa: F401
    except ImportError:
        _shim = types.ModuleType("pkg_resources")
        _shim.resource_filename = lambda package, name: name
        sys.modules["pkg_resources"] = _shim

import imagecorruptions.corruptions as ic  # noqa: E402

if _shim is not None and sys.modules.get("pkg_resources") is _shim:
    # imagecorruptions has bound what it needs: the stand-in must not stay visible to code that later imports
    # the real pkg_resources API (Hydra / Lightning plugin discovery in the same test process)
    del sys.modules["pkg_resources"]

# MapBench's severities of the imagecorruptions functions (easy, moderate, hard)
LEVELS = {"brightness": (2, 4, 5), "fog": (2, 4, 5), "motion_blur": (2, 4, 5), "snow": (1, 2, 3)}
LOW_LIGHT_LEVELS = (2, 3, 4)


def reference(name: str, x_uint8: np.ndarray, level: int) -> np.ndarray:
    """The reference corruption of a (H, W, 3) uint8 image, float in [0, 1] (before the uint8 cast)."""
    if name == "low_light":
        return low_light(x_uint8, level)
    return np.asarray(getattr(ic, name)(x_uint8, level), dtype=np.float64) / 255.0


def low_light(x_uint8: np.ndarray, level: int, rng: np.random.Generator | None = None) -> np.ndarray:
    """MapBench's low light at generator level ``level`` (indexing its 5-entry lists by the level itself)."""
    rng = np.random.default_rng(0) if rng is None else rng
    scale = [0.60, 0.50, 0.40, 0.30, 0.20][level]
    photons = 10 * [60, 25, 12, 5, 3][level]
    read = 0.1 * [0.08, 0.12, 0.18, 0.26, 0.38][level]
    x = x_uint8 / 255.0
    y = ((x - x.min()) / (x.max() - x.min())) ** 2 * scale
    p = np.uint8(np.clip(rng.poisson(y * photons) / photons, 0, 1) * 255) / 255.0
    return np.uint8(np.clip(p + rng.normal(size=p.shape, scale=read), 0, 1) * 255) / 255.0


def at_native(name: str, small: np.ndarray, native: tuple[int, int], level: int) -> np.ndarray:
    """The reference at the native size: ``small`` (h, w, 3) float brought to ``native`` (the view whose
    area-resize is ``small``, as ``corrupt(..., resolution="native")`` makes it), corrupted, area-resized."""
    from safemap_geo.data.corrupt.ops import native_view

    h, w = small.shape[:2]
    up = native_view(small, native)
    out = reference(name, np.round(up * 255).astype(np.uint8), level).astype(np.float32)
    return cv2.resize(out, (w, h), interpolation=cv2.INTER_AREA)


def scene(h: int, w: int, seed: int = 0) -> np.ndarray:
    """A road-like test view (h, w, 3) float32: sky and ground gradients, bright lane stripes, texture."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    img = np.empty((h, w, 3), np.float32)
    sky = yy < 0.4 * h
    img[...] = 0.25 + 0.1 * (yy / h)[..., None]
    img[sky] = np.array([0.6, 0.7, 0.85], np.float32) - 0.1 * (yy[sky] / h)[:, None]
    for k in range(4):
        x0 = w * (0.2 + 0.2 * k) + (yy - 0.4 * h) * (k - 1.5) * 0.8
        img[(np.abs(xx - x0) < 0.01 * w + 1) & ~sky] = 0.9
    small = rng.random((max(2, h // 8), max(2, w // 8), 3)).astype(np.float32)
    img += 0.15 * (cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR) - 0.5)
    img += 0.04 * (rng.random((h, w, 3), dtype=np.float32) - 0.5)
    return np.clip(img, 0, 1)
