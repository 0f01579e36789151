"""Image operations behind the MapBench camera corruptions, on one view or a stack of views.

Images here are numpy float32 ``(H, W, 3)`` (or ``(N, H, W, 3)`` where stated) RGB in [0, 1]. Every random
choice comes from a ``numpy.random.Generator`` passed in, so results are deterministic given its seed. The
formulas follow the public definitions used by MapBench / RoboBEV (which build on the ``imagecorruptions``
package); the implementations are this project's own.

Two resolutions (see ``docs/eval.md``): the plain forms work on the camera's native image as the reference
does. MapBench's loader then resizes the corrupted native ``(H, W)`` image to the model's ``(h, w)`` with
OpenCV's bilinear ``INTER_LINEAR`` (``mmcv.imresize``'s default): each output pixel mixes the 2 x 2 native
pixels around its centre (:func:`bilinear_taps`), with no anti-aliasing. The ``native_size`` forms of
:func:`snow` and :func:`low_light_bilinear` give that result on a view already at ``(h, w)``: the native image
under the four taps is the view's pixel (the view has no finer detail; :func:`native_view`), so only the
native-scale flakes / noise at the taps are made. :func:`fog` and :func:`motion_blur` with ``scale`` model the
resize of a smooth fog map and of a blur trail.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import torch

from safemap_geo.data.corrupt.resize import (
    bilinear_mix,
    bilinear_taps,
    native_view,
    resize_area,
    resize_bilinear,
    resize_nearest,
)

__all__ = [
    "hsv_value_shift",
    "low_light",
    "low_light_bilinear",
    "bilinear_taps",
    "bilinear_mix",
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
    "resize_bilinear",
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


def low_light_bilinear(
    x: np.ndarray,
    scale: float,
    c_poisson: float,
    c_gauss: float,
    rng: np.random.Generator,
    native: tuple[int, int],
) -> np.ndarray:
    """:func:`low_light` at the native size ``native = (H, W)``, then the loader's bilinear resize to the
    view.

    Under each output pixel the loader mixes four native pixels (:func:`bilinear_mix`) whose clean value is
    the view's pixel; their noise is independent. So the result is four independent draws of :func:`low_light`
    at the view's size mixed with the bilinear weights: the same distribution as corrupting the native image
    and resizing it (its mean is one noisy pixel's, its variance ``(wy_0^2 + wy_1^2)(wx_0^2 + wx_1^2)`` of
    it, 4 / 9 on average), at four times the cost of the view's size.

    Args:
        x: (h, w, 3) float32 in [0, 1].
        native: the native ``(H, W)``, at least twice the view's size on both axes for the taps to be distinct
            native pixels (900 x 1600 -> 128 x 352 is 7.03 x 4.55).
    """
    taps = np.stack([low_light(x, scale, c_poisson, c_gauss, rng) for _ in range(4)])
    return bilinear_mix(taps.reshape(2, 2, *x.shape), native, x.shape[:2])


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
        return i0, np.minimum(i0 + 1, n - 1), (pos - i0).astype(a.dtype)

    (r0, r1, fr), (c0, c1, fc) = axis(a.shape[0]), axis(a.shape[1])
    rows = a[r0] * (1.0 - fr)[:, None] + a[r1] * fr[:, None]
    return rows[:, c0] * (1.0 - fc)[None] + rows[:, c1] * fc[None]


def _snow_flakes(
    params: tuple[float, ...], native: tuple[int, int], rng: np.random.Generator
) -> tuple[np.ndarray, float]:
    """The reference's thresholded flake layer at the native size, before its blur: (H', W') float32 (the zoom
    may add a row or column beyond ``native``), and the blur angle in degrees."""
    mean, std, zoom, thresh = params[:4]
    ch, cw = int(math.ceil(native[0] / zoom)), int(math.ceil(native[1] / zoom))
    layer = linear_zoom((mean + std * rng.standard_normal((ch, cw))).astype(np.float32), zoom)
    layer[layer < thresh] = 0.0
    return np.clip(layer, 0.0, 1.0, out=layer), float(rng.uniform(-135.0, -45.0))


def _blur_at(
    layer: np.ndarray, rows: np.ndarray, cols: np.ndarray, radius: float, sigma: float, angle: float
) -> np.ndarray:
    """:func:`motion_blur` of a 2-D ``layer`` read only at ``rows x cols``: (..., R) and (..., C) int arrays
    with the same leading shape give (..., R, C), equal to ``motion_blur(layer, ...)[rows][:, cols]``."""
    offsets, weights = motion_blur_offsets(radius, sigma, angle)
    lh, lw = layer.shape
    flat = np.ascontiguousarray(layer).ravel()
    out = np.zeros((*rows.shape, cols.shape[-1]), dtype=layer.dtype)
    for (dy, dx), wt in zip(offsets.astype(np.int64), weights):
        r = (np.clip(rows + dy, 0, lh - 1) * lw).astype(np.int32)[..., :, None]
        c = np.clip(cols + dx, 0, lw - 1).astype(np.int32)[..., None, :]
        out += layer.dtype.type(wt) * flat.take(r + c)
    return out


def _whiten(x: np.ndarray, blend: float) -> np.ndarray:
    grey = cv2.cvtColor(x, cv2.COLOR_RGB2GRAY)[..., None]
    return blend * x + (1.0 - blend) * np.maximum(x, grey * 1.5 + 0.5)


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

    With ``native_size`` (H, W) larger than the image: snow on the native image, then the loader's bilinear
    resize. The thresholded layer is made at the native size; the blurred, rounded flakes (and their rotation)
    are computed only at the 2 x 2 native taps of each pixel (:func:`bilinear_taps`), added to the whitened
    view's pixel (the native image there, :func:`native_view`), clipped per tap and mixed
    (:func:`bilinear_mix`).

    Args:
        x: (h, w, 3) float32 in [0, 1].
        params: ``(mean, std, zoom, threshold, blur radius, blur sigma, blend)``.
        native_size: the native ``(H, W)`` that ``x`` was resized from (None: ``x`` is native).
    """
    radius, sigma, blend = params[4:]
    h, w = x.shape[:2]
    nh, nw = (h, w) if native_size is None else (int(native_size[0]), int(native_size[1]))
    layer, angle = _snow_flakes(params, (nh, nw), rng)
    base = _whiten(x, blend)
    if (nh, nw) == (h, w):
        layer = (np.round(motion_blur(layer, radius, sigma, angle) * 255.0) / 255.0)[:h, :w]
        return np.clip(base + (layer + layer[::-1, ::-1])[..., None], 0.0, 1.0).astype(np.float32)
    (r0, r1, _), (c0, c1, _) = bilinear_taps(nh, h), bilinear_taps(nw, w)
    rows, cols = np.stack([r0, r1]), np.stack([c0, c1])  # (2, h), (2, w): tap a of row i is rows[a, i]
    both_r = np.stack([rows.ravel(), nh - 1 - rows.ravel()])  # the taps and their 180-degree mirror images
    both_c = np.stack([cols.ravel(), nw - 1 - cols.ravel()])
    blurred = np.round(_blur_at(layer, both_r, both_c, radius, sigma, angle) * 255.0) / 255.0
    flakes = (blurred[0] + blurred[1]).reshape(2, h, 2, w).transpose(0, 2, 1, 3)  # (2, 2, h, w)
    taps = np.clip(base[None, None] + flakes[..., None], 0.0, 1.0)
    return bilinear_mix(taps, (nh, nw), (h, w))


def posterize(images: torch.Tensor, bits: int) -> torch.Tensor:
    """Keep the ``bits`` most significant bits of each 8-bit channel (PIL's posterize). (..., H, W) in
    [0, 1]."""
    if not 1 <= int(bits) <= 8:
        raise ValueError(f"posterize: bits must be in 1..8, got {bits}")
    q = torch.round(images.clamp(0.0, 1.0) * 255.0).to(torch.uint8)
    mask = (0xFF << (8 - int(bits))) & 0xFF
    return (q & mask).to(images.dtype) / 255.0
