"""Camera mosaics: every view of a rig in its surround layout, missing views marked."""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from safemap_geo.geometry import CameraRig  # noqa: E402

__all__ = ["mosaic_layout", "camera_mosaic", "to_hwc_uint8"]


def mosaic_layout(rig: CameraRig, layout: str = "surround") -> list[list[int | None]]:
    """Rows of camera indices (None = empty cell) for a mosaic.

    ``surround``: the conventional nuScenes 2 x 3 picture generalised to any rig: top row the cameras that
    look forward (|azimuth| < 90 deg) from left to right (descending azimuth), bottom row the others from
    back-left over back to back-right (ascending azimuth in [0, 360)). ``ring``: one row in
    :meth:`CameraRig.ring_order` (the panorama order).
    """
    if layout not in ("surround", "ring"):
        raise ValueError(f"unknown layout {layout!r}; valid layouts are ['surround', 'ring']")
    az = rig.azimuths().tolist()
    if layout == "ring":
        return [[rig.index(n) for n in rig.ring_order()]]
    front = sorted([i for i in range(len(rig)) if abs(az[i]) < 90.0], key=lambda i: -az[i])
    back = sorted([i for i in range(len(rig)) if abs(az[i]) >= 90.0], key=lambda i: az[i] % 360.0)
    rows = [r for r in (front, back) if r]
    cols = max(len(r) for r in rows)
    out = []
    for r in rows:
        pad = cols - len(r)
        out.append([None] * (pad // 2) + list(r) + [None] * (pad - pad // 2))
    return out


def to_hwc_uint8(images) -> np.ndarray:
    """(N, 3, H, W) float [0, 1] tensor/array or (N, H, W, 3) uint8 -> (N, H, W, 3) uint8."""
    if isinstance(images, torch.Tensor):
        images = images.detach().cpu().float().numpy()
    arr = np.asarray(images)
    if arr.ndim != 4:
        raise ValueError(f"images must have shape (N, 3, H, W) or (N, H, W, 3), got {arr.shape}")
    if arr.shape[1] == 3 and arr.shape[-1] != 3 or (arr.shape[1] == 3 and arr.dtype != np.uint8):
        arr = np.transpose(arr, (0, 2, 3, 1))
    if arr.shape[-1] != 3:
        raise ValueError(f"images must have 3 channels, got shape {arr.shape}")
    if arr.dtype != np.uint8:
        arr = np.round(np.clip(arr, 0.0, 1.0) * 255.0).astype(np.uint8)
    return arr


def camera_mosaic(
    images,
    rig: CameraRig,
    view_mask: Sequence[bool] | torch.Tensor | None = None,
    ax=None,
    layout: str = "surround",
    titles: bool = True,
    gap: int = 4,
):
    """Draw the views of one sample as a mosaic.

    Args:
        images: (N, 3, H, W) float in [0, 1] (tensor or array) or (N, H, W, 3) uint8, in ``rig.names`` order.
        rig: the rig (names, azimuths).
        view_mask: (N,) bool, False = missing (drawn black, hatched and labelled MISSING).
        ax: matplotlib axes to draw into (default: a new figure).
        layout: ``surround`` or ``ring`` (see :func:`mosaic_layout`).
        titles: write the camera names.
        gap: pixels between tiles.

    Returns:
        The axes.
    """
    arr = to_hwc_uint8(images)
    n, h, w, _ = arr.shape
    if n != len(rig):
        raise ValueError(f"images have {n} views but the rig has {len(rig)} cameras")
    mask = np.ones(n, dtype=bool) if view_mask is None else np.asarray(torch.as_tensor(view_mask).cpu(), dtype=bool)
    if mask.shape != (n,):
        raise ValueError(f"view_mask must have shape ({n},), got {mask.shape}")
    grid = mosaic_layout(rig, layout)
    rows, cols = len(grid), len(grid[0])
    canvas = np.full((rows * h + (rows - 1) * gap, cols * w + (cols - 1) * gap, 3), 255, dtype=np.uint8)
    for r, row in enumerate(grid):
        for c, i in enumerate(row):
            if i is None:
                continue
            y0, x0 = r * (h + gap), c * (w + gap)
            canvas[y0 : y0 + h, x0 : x0 + w] = arr[i] if mask[i] else 0
    if ax is None:
        fig = plt.figure(figsize=(cols * w / 100 * 1.2, rows * h / 100 * 1.2), dpi=100)
        ax = fig.add_axes([0, 0, 1, 1])
    ax.imshow(canvas, interpolation="nearest")
    ax.set_axis_off()
    for r, row in enumerate(grid):
        for c, i in enumerate(row):
            if i is None:
                continue
            y0, x0 = r * (h + gap), c * (w + gap)
            if titles:
                ax.text(x0 + 4, y0 + 4, rig.names[i], color="white", fontsize=7, va="top", ha="left",
                        bbox={"facecolor": "black", "alpha": 0.5, "pad": 1, "linewidth": 0})
            if not mask[i]:
                ax.add_patch(Rectangle((x0 - 0.5, y0 - 0.5), w, h, fill=False, hatch="//", edgecolor="red", linewidth=1.5))
                ax.text(x0 + w / 2, y0 + h / 2, "MISSING", color="red", fontsize=11, ha="center", va="center",
                        fontweight="bold")
    return ax
