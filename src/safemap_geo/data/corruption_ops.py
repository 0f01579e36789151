"""Image operations behind the MapBench camera corruptions, on one view or a stack of views.

Images here are numpy float32 ``(H, W, 3)`` (or ``(N, H, W, 3)`` where stated) RGB in [0, 1]. Every random
choice comes from a ``numpy.random.Generator`` passed in, so results are deterministic given its seed. The
formulas follow the public definitions used by MapBench / RoboBEV (which build on the ``imagecorruptions``
package); the implementations are this project's own.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import torch

__all__ = [
    "hsv_value_shift",
    "low_light",
    "plasma_fractal",
    "fog",
    "motion_blur_kernel",
    "motion_blur",
    "snow",
    "posterize",
]


def hsv_value_shift(images: torch.Tensor, delta: float) -> torch.Tensor:
    """Add ``delta`` to the HSV value channel (clipped to [0, 1]) keeping hue and saturation.

    Exact closed form of RGB -> HSV -> (V + delta) -> RGB: with ``V = max(R, G, B)`` every channel scales by
    ``V' / V``; black pixels (V = 0, no hue) become grey ``V'``.

    Args:
        images: (..., 3, H, W) float in [0, 1].
        delta: value shift.
    """
    v = images.amax(dim=-3, keepdim=True)
    v_new = (v + delta).clamp(0.0, 1.0)
    scale = v_new / v.clamp_min(1e-12)
    return torch.where(v > 0, images * scale, v_new.expand_as(images)).clamp(0.0, 1.0)


def _torch_normal(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    gen = torch.Generator().manual_seed(int(rng.integers(0, 2**63 - 1)))
    return torch.randn(shape, generator=gen, dtype=torch.float32).numpy()


def low_light(x: np.ndarray, scale: float, c_poisson: float, c_gauss: float, rng: np.random.Generator) -> np.ndarray:
    """Low light: ``((x - min) / (max - min)) ** 2 * scale`` (imadjust with gamma 2), then sensor noise.

    The noise is the Poisson-Gaussian model (photon count ``c_poisson``, read noise ``c_gauss``), drawn in its
    Gaussian form ``x + sqrt(x / c_poisson + c_gauss**2) * z`` (one normal draw; exact Poisson sampling is
    about 5x slower and looks the same at these counts).

    Args:
        x: (H, W, 3) float32 in [0, 1].
    """
    lo, hi = float(x.min()), float(x.max())
    y = ((x - lo) / max(hi - lo, 1e-6)) ** 2 * scale
    z = _torch_normal(rng, y.shape)
    return np.clip(y + np.sqrt(y / c_poisson + c_gauss**2) * z, 0.0, 1.0).astype(np.float32)


def plasma_fractal(size: int, decay: float, rng: np.random.Generator) -> np.ndarray:
    """A diamond-square plasma fractal (size, size) in [0, 1]; ``size`` a power of two, toroidal.

    The random displacement shrinks by ``decay`` squared per octave (larger ``decay``: smoother map).
    """
    if size < 2 or size & (size - 1):
        raise ValueError(f"plasma_fractal: size must be a power of two >= 2, got {size}")
    m = np.zeros((size, size), dtype=np.float64)
    step, amp = size, 100.0
    while step >= 2:
        half = step // 2
        corner = m[0:size:step, 0:size:step]
        # squares: centre = mean of its 4 corners + noise
        acc = corner + np.roll(corner, -1, axis=0)
        acc = acc + np.roll(acc, -1, axis=1)
        m[half::step, half::step] = acc / 4 + amp * rng.uniform(-amp, amp, acc.shape)
        centre = m[half::step, half::step]
        # diamonds: edge midpoints = mean of 2 corners and 2 centres + noise
        top = corner + np.roll(corner, -1, axis=1)  # corners left/right of a top-edge midpoint
        top = top + centre + np.roll(centre, 1, axis=0)
        m[0:size:step, half::step] = top / 4 + amp * rng.uniform(-amp, amp, top.shape)
        left = corner + np.roll(corner, -1, axis=0)
        left = left + centre + np.roll(centre, 1, axis=1)
        m[half::step, 0:size:step] = left / 4 + amp * rng.uniform(-amp, amp, left.shape)
        step = half
        amp /= decay
    m -= m.min()
    return (m / max(m.max(), 1e-12)).astype(np.float32)


def fog(x: np.ndarray, thickness: float, smoothness: float, rng: np.random.Generator) -> np.ndarray:
    """Fog: add ``thickness`` times a plasma fractal, then renormalise by ``max / (max + thickness)``.

    Args:
        x: (H, W, 3) float32 in [0, 1].
    """
    h, w = x.shape[:2]
    size = 1 << max(1, math.ceil(math.log2(max(h, w))))
    layer = plasma_fractal(size, smoothness, rng)[:h, :w, None]
    peak = float(x.max())
    return np.clip((x + thickness * layer) * peak / (peak + thickness), 0.0, 1.0).astype(np.float32)


def motion_blur_kernel(radius: float, sigma: float, angle_deg: float) -> np.ndarray:
    """A one-sided directional blur kernel (k, k) float32 summing to 1.

    ``2 radius + 1`` taps along the direction ``angle_deg`` (image axes, degrees), weighted by a half Gaussian
    of ``sigma`` pixels that starts at the kernel centre (a motion trail).
    """
    width = int(2 * round(radius) + 1)
    if width < 1 or sigma <= 0:
        raise ValueError(f"motion_blur_kernel: need radius >= 0 and sigma > 0, got radius={radius}, sigma={sigma}")
    taps = np.exp(-(np.arange(width, dtype=np.float64) ** 2) / (2 * sigma**2))
    taps /= taps.sum()
    a = math.radians(angle_deg)
    size = 2 * width + 1
    kernel = np.zeros((size, size), dtype=np.float64)
    c = width
    for i, t in enumerate(taps):
        dy = -math.ceil(i * math.sin(a) - 0.5)
        dx = -math.ceil(i * math.cos(a) - 0.5)
        kernel[c + dy, c + dx] += t
    return kernel.astype(np.float32)


def motion_blur(x: np.ndarray, radius: float, sigma: float, angle_deg: float) -> np.ndarray:
    """Directional motion blur (see :func:`motion_blur_kernel`), replicated borders. ``x`` (H, W[, C]) float32."""
    k = motion_blur_kernel(radius, sigma, angle_deg)
    return cv2.filter2D(x, -1, k, borderType=cv2.BORDER_REPLICATE)


def _clipped_zoom(layer: np.ndarray, zoom: float) -> np.ndarray:
    """Zoom the centre of a (H, W) layer by ``zoom`` >= 1 back to (H, W) (bilinear)."""
    h, w = layer.shape
    ch, cw = max(1, int(math.ceil(h / zoom))), max(1, int(math.ceil(w / zoom)))
    top, left = (h - ch) // 2, (w - cw) // 2
    return cv2.resize(layer[top : top + ch, left : left + cw], (w, h), interpolation=cv2.INTER_LINEAR)


def snow(
    x: np.ndarray,
    params: tuple[float, float, float, float, float, float, float],
    rng: np.random.Generator,
    pixel_scale: float = 1.0,
) -> np.ndarray:
    """Snow (imagecorruptions' model): a thresholded, zoomed, motion-blurred noise layer over a whitened image.

    Args:
        x: (H, W, 3) float32 in [0, 1].
        params: ``(mean, std, zoom, threshold, blur radius, blur sigma, blend)``.
        pixel_scale: multiplies the blur radius and sigma (pixel sizes).
    """
    mean, std, zoom, thresh, radius, sigma, blend = params
    h, w = x.shape[:2]
    layer = mean + std * _torch_normal(rng, (h, w))
    layer = _clipped_zoom(layer.astype(np.float32), zoom)
    layer[layer < thresh] = 0.0
    layer = np.clip(layer, 0.0, 1.0)
    layer = np.round(layer * 255.0) / 255.0  # the reference quantises the layer to 8 bits before blurring
    angle = rng.uniform(-135.0, -45.0)
    layer = motion_blur(layer.astype(np.float32), max(1.0, radius * pixel_scale), max(0.5, sigma * pixel_scale), angle)
    grey = cv2.cvtColor(x, cv2.COLOR_RGB2GRAY)[..., None]
    base = blend * x + (1.0 - blend) * np.maximum(x, grey * 1.5 + 0.5)
    flakes = layer + layer[::-1, ::-1]
    return np.clip(base + flakes[..., None], 0.0, 1.0).astype(np.float32)


def posterize(images: torch.Tensor, bits: int) -> torch.Tensor:
    """Keep the ``bits`` most significant bits of each 8-bit channel (PIL's posterize). (..., H, W) in [0, 1]."""
    if not 1 <= int(bits) <= 8:
        raise ValueError(f"posterize: bits must be in 1..8, got {bits}")
    q = torch.round(images.clamp(0.0, 1.0) * 255.0).to(torch.uint8)
    mask = (0xFF << (8 - int(bits))) & 0xFF
    return (q & mask).to(images.dtype) / 255.0
