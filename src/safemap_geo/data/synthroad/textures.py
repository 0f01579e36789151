"""Process-wide noise textures for the ground raster and the sensor (made once, cropped per scene).

A texture is a fixed-seed sum of octaves of smoothed value noise, so every process (and every DataLoader
worker) builds the same pixels: rendering stays deterministic per scene seed. Scenes take crops at offsets
drawn from their own generator instead of making fresh noise, which keeps rendering fast.
"""

from __future__ import annotations

import functools

import cv2
import numpy as np

__all__ = ["noise_texture", "grain_texture", "crop"]


def _octave(rng: np.random.Generator, size: int, cell: int) -> np.ndarray:
    """Value noise (size, size) float32 of feature size ``cell`` pixels, zero mean and unit std."""
    small = max(2, size // cell + 2)
    base = rng.standard_normal((small, small)).astype(np.float32)
    up = cv2.resize(base, (small * cell, small * cell), interpolation=cv2.INTER_CUBIC)[:size, :size]
    return (up - up.mean()) / (up.std() + 1e-6)


@functools.lru_cache(maxsize=4)
def noise_texture(size: int = 1536, channels: int = 3, seed: int = 20240601) -> np.ndarray:
    """A grain-plus-blotch noise texture (size, size, channels) uint8 centred on 128 (std about 20).

    Channels share the luminance pattern and differ by a small chroma grain. Cached per process; treat the
    result as read-only.
    """
    if size < 16 or channels < 1:
        raise ValueError(
            f"noise_texture: size must be >= 16 and channels >= 1, got size={size}, channels={channels}"
        )
    rng = np.random.default_rng(seed)
    grain = cv2.GaussianBlur(rng.standard_normal((size, size)).astype(np.float32), (0, 0), 0.7)
    grain /= grain.std() + 1e-6
    lum = (
        0.55 * grain
        + 0.35 * _octave(rng, size, 6)
        + 0.45 * _octave(rng, size, 40)
        + 0.35 * _octave(rng, size, 200)
    )
    lum /= lum.std() + 1e-6
    out = np.empty((size, size, channels), dtype=np.uint8)
    for c in range(channels):
        chroma = 0.15 * rng.standard_normal((size, size)).astype(np.float32)
        out[..., c] = np.clip(128.0 + 20.0 * (lum + chroma), 0, 255).astype(np.uint8)
    out.setflags(write=False)
    return out


@functools.lru_cache(maxsize=2)
def grain_texture(size: int = 1536, seed: int = 20240602) -> np.ndarray:
    """Fine sensor grain (size, size, 3) uint8 centred on 128 (std about 20), independent per channel."""
    if size < 16:
        raise ValueError(f"grain_texture: size must be >= 16, got {size}")
    rng = np.random.default_rng(seed)
    g = cv2.GaussianBlur(rng.standard_normal((size, size, 3)).astype(np.float32), (0, 0), 0.5)
    g /= g.std() + 1e-6
    out = np.clip(128.0 + 20.0 * g, 0, 255).astype(np.uint8)
    out.setflags(write=False)
    return out


def crop(texture: np.ndarray, shape: tuple[int, int], offset: tuple[int, int]) -> np.ndarray:
    """A crop (h, w, C) of a texture at an offset (wrapped into range), a view; tiles it if it is too small.

    The view has contiguous rows of pixels, which OpenCV accepts as input without a copy.
    """
    h, w = shape
    th, tw = texture.shape[:2]
    if h > th or w > tw:
        reps = (-(-h // th) + 1, -(-w // tw) + 1) + (1,) * (texture.ndim - 2)
        texture = np.tile(texture, reps)
        th, tw = texture.shape[:2]
    r = int(offset[0]) % (th - h + 1)
    c = int(offset[1]) % (tw - w + 1)
    return texture[r : r + h, c : c + w]
