"""The reference corruptions for the parity tests: the ``imagecorruptions`` package (dev dependency, imported
without its OpenCV dependency; two shims for what it expects of an older numpy / setuptools) and the low light
and colour quantisation of MapBench's generator code (RoboBEV's ``LowLight`` and ``ColorQuant``), written out
here from their published definitions.

The pipeline is MapBench's: the generator corrupts the native camera image, casts it to ``uint8`` and writes
it; the model's loader reads it and resizes it with ``mmcv.imresize``'s default, bilinear interpolation
(OpenCV ``INTER_LINEAR``: two taps per axis, no anti-aliasing), the float image of ``to_float32=True``.
"""

from __future__ import annotations

import sys
import types

import cv2
import numpy as np
from PIL import Image, ImageOps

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
# and MapBench's generator levels of its own low light and colour quantisation
LEVELS = {
    "brightness": (2, 4, 5),
    "fog": (2, 4, 5),
    "motion_blur": (2, 4, 5),
    "snow": (1, 2, 3),
    "low_light": (2, 3, 4),
    "color_quant": (1, 2, 3),
}
LOW_LIGHT_LEVELS = LEVELS["low_light"]


def reference(name: str, x_uint8: np.ndarray, level: int) -> np.ndarray:
    """The reference corruption of a (H, W, 3) uint8 image, float in [0, 1] (before the uint8 cast)."""
    if name == "low_light":
        return low_light(x_uint8, level)
    if name == "color_quant":
        return color_quant(x_uint8, level)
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


def color_quant(x_uint8: np.ndarray, level: int) -> np.ndarray:
    """MapBench's colour quantisation at generator level ``level``: PIL's posterize to ``5 - level`` bits."""
    return np.asarray(ImageOps.posterize(Image.fromarray(x_uint8), 5 - level), dtype=np.float64) / 255.0


def loader_resize(x: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """The loader's resize of a float image to ``size = (h, w)``: ``mmcv.imresize`` bilinear (cv2)."""
    return cv2.resize(x.astype(np.float32), (size[1], size[0]), interpolation=cv2.INTER_LINEAR)


def from_native(name: str, native_img: np.ndarray, size: tuple[int, int], level: int) -> np.ndarray:
    """MapBench's pipeline on a native (H, W, 3) float image: corrupted, written as ``uint8``, read and
    resized to ``size`` by the loader."""
    out = reference(name, np.round(native_img * 255).astype(np.uint8), level)
    # the generator's ``astype(np.uint8)`` truncates; 1e-6 keeps the already 8-bit results at their level
    return loader_resize(np.clip(out * 255.0 + 1e-6, 0, 255).astype(np.uint8) / 255.0, size)


def at_native(name: str, small: np.ndarray, native: tuple[int, int], level: int) -> np.ndarray:
    """The reference at the native size for a view that has no native image: ``small`` (h, w, 3) float brought
    to ``native`` (the view whose loader resize is ``small``, as ``corrupt(..., resolution="native")`` makes
    it), then :func:`from_native`."""
    from safemap_geo.data.corrupt.ops import native_view

    return from_native(name, native_view(small, native), small.shape[:2], level)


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
