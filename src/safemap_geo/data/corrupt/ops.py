"""Image operations behind the MapBench camera corruptions, on one view or a stack of views.

Images here are numpy float32 ``(H, W, 3)`` (or ``(N, H, W, 3)`` where stated) RGB in [0, 1]. Every random
choice comes from a ``numpy.random.Generator`` passed in, so results are deterministic given its seed. The
formulas follow the public definitions used by MapBench / RoboBEV (which build on the ``imagecorruptions``
package); the implementations are this project's own.

Two resolutions (see ``docs/eval.md``): the ``*_native`` forms and :func:`fog` / :func:`motion_blur` with
``scale=(1, 1)`` work on the camera's native image as the reference does; the ``scale`` / ``block`` arguments
give the same measured strength on an image already resized by ``scale = (h / H, w / W)`` from the native
``(H, W)``, as if the corruption had been applied at ``(H, W)`` and the result area-resized to ``(h, w)``.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import scipy.special
import torch

__all__ = [
    "hsv_value_shift",
    "low_light",
    "low_light_averaged",
    "area_samples",
    "plasma_fractal",
    "fog",
    "motion_blur_offsets",
    "motion_blur_kernel",
    "motion_blur",
    "linear_zoom",
    "snow",
    "posterize",
    "resize_nearest",
    "resize_area",
    "native_view",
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


def resize_nearest(x: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Nearest-neighbour resize of (H, W[, C]) to ``size = (h, w)`` (upsampling to the native grid)."""
    h, w = size
    return x if x.shape[:2] == (h, w) else cv2.resize(x, (w, h), interpolation=cv2.INTER_NEAREST_EXACT)


def native_view(x: np.ndarray, size: tuple[int, int], iterations: int = 2) -> np.ndarray:
    """A view at the larger ``size = (H, W)`` whose area-resize back to ``x.shape[:2]`` is ``x``.

    Nearest-neighbour upsampling (pixel-centre aligned), then ``iterations`` back-projection steps (the
    upsampled residual ``x - area(u)`` added to ``u``): exact for integer ratios, and for 128 x 352 from
    900 x 1600 a mean error of 5e-5 after two steps (larger only beside edges where the exact native values
    would leave [0, 1]). It stands in for the camera's native image when only the resized one exists.
    """
    u = resize_nearest(x, size)
    for _ in range(iterations):
        u = np.clip(u + resize_nearest(x - resize_area(u, x.shape[:2]), size), 0.0, 1.0)
    return u.astype(x.dtype, copy=False)


def resize_area(x: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Pixel-area resize of (H, W[, C]) to ``size = (h, w)`` (the anti-aliased downsampling of a camera
    image)."""
    h, w = size
    if x.shape[:2] == (h, w):
        return x
    down = h <= x.shape[0] and w <= x.shape[1]
    return cv2.resize(x, (w, h), interpolation=cv2.INTER_AREA if down else cv2.INTER_LINEAR)


def area_samples(native: tuple[int, int], size: tuple[int, int]) -> float:
    """The effective number of native pixels one pixel of an area resize from ``native`` to ``size`` averages.

    Per axis the mean over output pixels of ``(sum w)^2 / sum w^2`` over its overlap weights ``w`` (``H / h``
    for integer ratios, a little more otherwise); the product of the two axes: independent per-pixel noise
    keeps ``1 / area_samples`` of its variance.
    """

    def axis(n_in: int, n_out: int) -> float:
        r = n_in / n_out
        total = 0.0
        for j in range(n_out):
            a, b = j * r, (j + 1) * r
            cells = np.arange(math.floor(a), math.ceil(b))
            w = np.minimum(cells + 1, b) - np.maximum(cells, a)
            total += w.sum() ** 2 / (w**2).sum()
        return total / n_out

    return axis(int(native[0]), int(size[0])) * axis(int(native[1]), int(size[1]))


def _imadjust_gamma2(x: np.ndarray, scale: float) -> np.ndarray:
    lo, hi = float(x.min()), float(x.max())
    return ((x - lo) / max(hi - lo, 1e-6)) ** 2 * scale


def _floor8(x: np.ndarray) -> np.ndarray:
    return np.floor(x * 255.0) / 255.0


def low_light(
    x: np.ndarray, scale: float, c_poisson: float, c_gauss: float, rng: np.random.Generator
) -> np.ndarray:
    """Low light as the reference does it: imadjust with gamma 2 to ``[0, scale]``, then sensor noise.

    ``y = ((x - min) / (max - min)) ** 2 * scale``; photon noise ``Poisson(y c_poisson) / c_poisson`` and read
    noise ``N(0, c_gauss^2)``, each followed by a clip to [0, 1] and an 8-bit truncation (the reference writes
    ``uint8`` between the two steps).

    Args:
        x: (H, W, 3) float32 in [0, 1].
    """
    y = _imadjust_gamma2(x.astype(np.float64), scale)
    p = _floor8(np.clip(rng.poisson(y * c_poisson) / c_poisson, 0.0, 1.0))
    q = np.clip(p + c_gauss * rng.standard_normal(y.shape), 0.0, 1.0)
    return _floor8(q).astype(np.float32)


def low_light_averaged(
    x: np.ndarray,
    scale: float,
    c_poisson: float,
    c_gauss: float,
    rng: np.random.Generator,
    block: float = 1.0,
) -> np.ndarray:
    """:func:`low_light` as seen after averaging ``block`` native pixels into one (area downsampling).

    Each output pixel is the mean of ``block`` independent native pixels of the same clean value, so it has
    the mean of one noisy pixel and ``1 / block`` of its variance: the noise is drawn as a Gaussian with those
    two moments (the noisy pixel modelled as ``N(y, y / c_poisson + c_gauss^2)`` censored to [0, 1], less the
    reference's two 8-bit truncations, half a level each).

    Args:
        x: (h, w, 3) float32 in [0, 1].
        block: the number of native pixels an output pixel averages (>= 1), e.g. :func:`area_samples`.
    """
    if block < 1.0:
        raise ValueError(f"low_light_averaged: block must be >= 1, got {block}")
    y = _imadjust_gamma2(x.astype(np.float64), scale)
    sigma = np.sqrt(np.maximum(y, 0.0) / c_poisson + c_gauss**2)
    a, b = -y / sigma, (1.0 - y) / sigma
    pa, pb = scipy.special.ndtr(a), scipy.special.ndtr(b)
    da, db = np.exp(-0.5 * a * a) / math.sqrt(2 * math.pi), np.exp(-0.5 * b * b) / math.sqrt(2 * math.pi)
    inside = pb - pa
    mean = (1.0 - pb) + y * inside + sigma * (da - db)
    second = (
        (1.0 - pb) + (y * y + sigma**2) * inside + 2 * y * sigma * (da - db) + sigma**2 * (a * da - b * db)
    )
    var = np.maximum(second - mean**2, 0.0) + 2.0 / (12.0 * 255.0**2)
    out = mean - 0.5 / 255.0 + np.sqrt(var / block) * rng.standard_normal(y.shape)
    return np.clip(out, 0.0, 1.0).astype(np.float32)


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


def _next_pow2(n: float) -> int:
    return 1 << max(1, math.ceil(math.log2(max(n, 2))))


def fog(
    x: np.ndarray,
    thickness: float,
    smoothness: float,
    rng: np.random.Generator,
    native_size: tuple[int, int] | None = None,
) -> np.ndarray:
    """Fog: add ``thickness`` times a plasma fractal, then renormalise by ``max / (max + thickness)``.

    The fractal is the reference's: a map of the next power of two of the native image's longer side, its
    top-left ``native_size`` corner. For a smaller image the map is drawn at the smallest power of two that
    keeps at least one map cell per pixel and the same corner is area-resized onto the image (the octaves
    finer than a pixel, which downsampling would average away, are not drawn).

    Args:
        x: (h, w, 3) float32 in [0, 1].
        native_size: the native ``(H, W)`` that ``x`` was resized from (None: ``x`` is native).
    """
    h, w = x.shape[:2]
    nh, nw = (h, w) if native_size is None else (int(native_size[0]), int(native_size[1]))
    full = _next_pow2(max(nh, nw))
    if (nh, nw) == (h, w):
        layer = plasma_fractal(full, smoothness, rng)[:h, :w]
    else:
        size = min(full, _next_pow2(full * max(h / nh, w / nw)))
        ch, cw = max(1, round(nh * size / full)), max(1, round(nw * size / full))
        layer = resize_area(plasma_fractal(size, smoothness, rng)[:ch, :cw], (h, w))
    peak = float(x.max())
    return np.clip((x + thickness * layer[..., None]) * peak / (peak + thickness), 0.0, 1.0).astype(
        np.float32
    )


def motion_blur_offsets(radius: float, sigma: float, angle_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """The reference's motion trail: pixel offsets (k, 2) as (dy, dx) and weights (k,) summing to 1.

    ``k = 2 radius + 1`` taps along ``angle_deg`` (image axes), weighted by a half Gaussian of ``sigma``
    pixels starting at the pixel itself; output pixel ``p`` takes ``sum_i w_i * x[p + offset_i]``.
    """
    width = int(2 * round(radius) + 1)
    if radius < 0 or sigma <= 0:
        raise ValueError(f"motion_blur: need radius >= 0 and sigma > 0, got radius={radius}, sigma={sigma}")
    taps = np.exp(-(np.arange(width, dtype=np.float64) ** 2) / (2 * sigma**2))
    taps /= taps.sum()
    a = math.radians(angle_deg)
    i = np.arange(width, dtype=np.float64)
    # the reference shifts the image by (dy, dx) = -ceil(i (sin, cos) - 0.5), i.e. it reads x[p - shift]
    dy = np.ceil(i * math.sin(a) - 0.5)
    dx = np.ceil(i * math.cos(a) - 0.5)
    return np.stack([dy, dx], axis=1), taps


def motion_blur_kernel(
    radius: float, sigma: float, angle_deg: float, scale: tuple[float, float] = (1.0, 1.0)
) -> np.ndarray:
    """The correlation kernel (k, k) float32 (sum 1) of :func:`motion_blur_offsets`.

    With ``scale = (sy, sx)`` < 1 (an image resized by that factor from the native one) every tap lands at
    ``offset * scale`` and is split bilinearly over its 4 neighbouring pixels: the trail the native blur
    leaves after area downsampling.
    """
    offsets, taps = motion_blur_offsets(radius, sigma, angle_deg)
    pos = offsets * np.asarray(scale, dtype=np.float64)[None]
    half = int(math.ceil(np.abs(pos).max())) + 1
    kernel = np.zeros((2 * half + 1, 2 * half + 1), dtype=np.float64)
    base = np.floor(pos).astype(int)
    frac = pos - base
    for (y0, x0), (fy, fx), t in zip(base, frac, taps):
        for oy, wy in ((0, 1.0 - fy), (1, fy)):
            for ox, wx in ((0, 1.0 - fx), (1, fx)):
                if wy * wx > 0:
                    kernel[half + y0 + oy, half + x0 + ox] += t * wy * wx
    return kernel.astype(np.float32)


def motion_blur(
    x: np.ndarray, radius: float, sigma: float, angle_deg: float, scale: tuple[float, float] = (1.0, 1.0)
) -> np.ndarray:
    """Directional motion blur (see :func:`motion_blur_kernel`), replicated borders. ``x`` (H, W[, C])
    float32."""
    k = motion_blur_kernel(radius, sigma, angle_deg, scale)
    return cv2.filter2D(x, -1, k, borderType=cv2.BORDER_REPLICATE)


def linear_zoom(a: np.ndarray, zoom: float) -> np.ndarray:
    """Bilinear zoom of a 2-D array, equal to ``scipy.ndimage.zoom(a, zoom, order=1)`` (corner-aligned grid).

    The output is ``round(n * zoom)`` long per axis and samples the input at ``i (n - 1) / (n_out - 1)``; done
    as two separable gathers (about twice as fast as scipy's spline path on the snow layer, measured side by
    side on 225 x 400 -> 900 x 1600).
    """

    def axis(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        m = int(round(n * zoom))
        pos = np.arange(m) * ((n - 1) / (m - 1)) if m > 1 else np.zeros(1)
        i0 = np.clip(np.floor(pos).astype(int), 0, max(n - 2, 0))
        return i0, np.minimum(i0 + 1, n - 1), pos - i0

    (r0, r1, fr), (c0, c1, fc) = axis(a.shape[0]), axis(a.shape[1])
    rows = a[r0] * (1.0 - fr)[:, None] + a[r1] * fr[:, None]
    return rows[:, c0] * (1.0 - fc)[None] + rows[:, c1] * fc[None]


def snow(
    x: np.ndarray,
    params: tuple[float, float, float, float, float, float, float],
    rng: np.random.Generator,
    native_size: tuple[int, int] | None = None,
) -> np.ndarray:
    """Snow (imagecorruptions' model).

    A normal noise layer (``mean``, ``std``) of the centre ``1 / zoom`` crop is zoomed back (bilinear, as
    ``scipy.ndimage.zoom``: :func:`linear_zoom`), thresholded, clipped, motion-blurred at an angle uniform in
    [-135, -45] deg and rounded to 8 bits (then cropped to the image); the image is whitened
    (``blend x + (1 - blend) max(x, 1.5 grey + 0.5)``) and the layer and its 180-degree rotation are added.

    With ``native_size`` (H, W) larger than the image, the flakes are made as at the native resolution (noise,
    zoom and threshold there), the thresholded layer is area-resized to the image and blurred with the native
    trail scaled to the image (:func:`motion_blur_kernel`); only the final clip is taken at the image's size.

    Args:
        x: (h, w, 3) float32 in [0, 1].
        params: ``(mean, std, zoom, threshold, blur radius, blur sigma, blend)``.
        native_size: the native ``(H, W)`` that ``x`` was resized from (None: ``x`` is native).
    """
    mean, std, zoom, thresh, radius, sigma, blend = params
    h, w = x.shape[:2]
    nh, nw = (h, w) if native_size is None else (int(native_size[0]), int(native_size[1]))
    ch, cw = int(math.ceil(nh / zoom)), int(math.ceil(nw / zoom))
    crop = mean + std * rng.standard_normal((ch, cw))
    layer = linear_zoom(crop, zoom)
    layer[layer < thresh] = 0.0
    layer = np.clip(layer, 0.0, 1.0).astype(np.float32)
    angle = rng.uniform(-135.0, -45.0)
    if (nh, nw) == (h, w):
        layer = (np.round(motion_blur(layer, radius, sigma, angle) * 255.0) / 255.0)[:h, :w]
    else:  # the native 8-bit rounding averages out in the downsampling
        layer = resize_area(np.ascontiguousarray(layer[:nh, :nw]), (h, w))
        layer = motion_blur(layer, radius, sigma, angle, scale=(h / nh, w / nw))
    grey = cv2.cvtColor(x, cv2.COLOR_RGB2GRAY)[..., None]
    base = blend * x + (1.0 - blend) * np.maximum(x, grey * 1.5 + 0.5)
    flakes = layer + layer[::-1, ::-1]
    return np.clip(base + flakes[..., None], 0.0, 1.0).astype(np.float32)


def posterize(images: torch.Tensor, bits: int) -> torch.Tensor:
    """Keep the ``bits`` most significant bits of each 8-bit channel (PIL's posterize). (..., H, W) in
    [0, 1]."""
    if not 1 <= int(bits) <= 8:
        raise ValueError(f"posterize: bits must be in 1..8, got {bits}")
    q = torch.round(images.clamp(0.0, 1.0) * 255.0).to(torch.uint8)
    mask = (0xFF << (8 - int(bits))) & 0xFF
    return (q & mask).to(images.dtype) / 255.0
