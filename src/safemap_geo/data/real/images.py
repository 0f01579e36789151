"""Camera images of the real data sets: the JPEG check of the index scan and decoding at a target size.

Images are decoded with OpenCV at a reduced size where the target allows (``IMREAD_REDUCED_COLOR_2/4/8``)
and resized to the target (bilinear for the mild rest of the scaling, else ``INTER_AREA``). Stretched
(nuScenes) or fitted and zero-padded at the bottom / right (Argoverse 2, whose front centre camera is
portrait; MapTR pads the same way). A fitted image is resized to a whole number of pixels on each axis, so
its content scales are ``w / W`` and ``h / H``, one per axis (:func:`image_scales`); the camera matrix takes
those (:func:`~safemap_geo.geometry.scale_intrinsics`, the pixel-centre rule).
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

__all__ = ["check_jpeg", "decode_image", "fit_image", "image_scales"]

_REDUCED = ((8, cv2.IMREAD_REDUCED_COLOR_8), (4, cv2.IMREAD_REDUCED_COLOR_4), (2, cv2.IMREAD_REDUCED_COLOR_2))


def check_jpeg(path: Path) -> str | None:
    """None when ``path`` is a JPEG with start and end markers, else the problem (``missing`` /
    ``corrupt``)."""
    try:
        size = path.stat().st_size
        if size < 4:
            return "corrupt"
        with open(path, "rb") as f:
            head = f.read(2)
            f.seek(-2, os.SEEK_END)
            tail = f.read(2)
    except FileNotFoundError:
        return "missing"
    except OSError:
        return "corrupt"
    return None if head == b"\xff\xd8" and tail == b"\xff\xd9" else "corrupt"


def fit_image(width: int, height: int, size: tuple[int, int]) -> tuple[float, int, int]:
    """``(scale, w, h)``: the one scale that fits a ``width x height`` image into ``size`` (H, W), and the
    scaled size rounded to whole pixels (the rest of the target is padding)."""
    th, tw = size
    if width < 1 or height < 1:
        raise ValueError(f"image size must be positive, got {width}x{height}")
    s = min(tw / width, th / height)
    return s, max(1, min(tw, round(width * s))), max(1, min(th, round(height * s)))


def image_scales(width: int, height: int, size: tuple[int, int], pad: bool) -> tuple[int, int, float, float]:
    """``(w, h, sx, sy)``: the content size of a ``width x height`` image decoded into ``size`` (H, W) and its
    scales per axis, ``sx = w / width``, ``sy = h / height`` (fitted with ``pad``, else stretched)."""
    th, tw = size
    w, h = fit_image(width, height, size)[1:] if pad else (tw, th)
    return w, h, w / width, h / height


def decode_image(
    path: Path, width: int, height: int, size: tuple[int, int], pad: bool = False
) -> tuple[np.ndarray, float, float]:
    """Decode a JPEG of ``width x height`` to RGB uint8 ``size`` (H, W); returns ``(image, sx, sy)``.

    OpenCV decodes at the largest reduction (8, 4, 2) that keeps both sides at least the target's, then
    resizes (bilinear when the remaining factor is at least 1/2 on both axes, else ``INTER_AREA``). With
    ``pad`` the aspect is kept (:func:`fit_image`, zero padding bottom/right), else the image is stretched to
    ``size``. ``(sx, sy)`` are the per-axis scales of the image content (:func:`image_scales`).

    Raises:
        ValueError: the file is missing, cannot be decoded, or is not ``width x height``.
    """
    th, tw = size
    w, h, sx, sy = image_scales(width, height, size, pad)
    flag, factor = cv2.IMREAD_COLOR, 1
    for r, f in _REDUCED:
        if width % r == 0 and height % r == 0 and width // r >= w and height // r >= h:
            flag, factor = f, r
            break
    img = cv2.imread(str(path), flag) if path.is_file() else None
    if img is None:
        problem = "missing" if not path.is_file() else "not a decodable JPEG (corrupt file)"
        raise ValueError(f"image {path}: {problem}")
    if img.shape[:2] != (height // factor, width // factor):
        raise ValueError(
            f"image {path}: decoded size {img.shape[1] * factor}x{img.shape[0] * factor} (W x H), "
            f"the index says {width}x{height}"
        )
    if img.shape[:2] != (h, w):
        # after a reduced decode the rest of the scaling is mild: bilinear is ~4x cheaper than INTER_AREA and
        # does not alias above a factor 1/2; a stronger reduction averages (INTER_AREA)
        mild = w >= img.shape[1] / 2 and h >= img.shape[0] / 2
        img = cv2.resize(img, (w, h), interpolation=cv2.INTER_LINEAR if mild else cv2.INTER_AREA)
    img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    if (h, w) != (th, tw):
        out = np.zeros((th, tw, 3), dtype=np.uint8)
        out[:h, :w] = img
        img = out
    return img, sx, sy
