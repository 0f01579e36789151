"""Camera mosaics: every view of a rig in its surround layout, missing views marked, map vectors projected."""

from __future__ import annotations

from collections.abc import Iterator, Sequence

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from safemap_geo.geometry import CameraRig, project_points  # noqa: E402
from safemap_geo.viz.bev import CLASS_COLOURS  # noqa: E402

__all__ = ["mosaic_layout", "camera_mosaic", "project_polylines", "to_hwc_uint8"]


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


def _densify(line: np.ndarray, step: float) -> np.ndarray:
    """A (P, 2) polyline with extra points so that no segment is longer than ``step`` metres."""
    out = [line[:1]]
    for a, b in zip(line[:-1], line[1:]):
        k = max(1, int(np.ceil(np.linalg.norm(b - a) / step)))
        out.append(a + (b - a) * (np.arange(1, k + 1)[:, None] / k))
    return np.concatenate(out)


def project_polylines(
    pts, rig: CameraRig, height: float = 0.0, step: float = 0.5, min_depth: float = 0.5
) -> list[list[tuple[int, np.ndarray]]]:
    """Ego-frame map polylines on the plane ``z = height`` as seen by every camera.

    Each polyline is resampled every ``step`` metres, the points are projected (:func:`project_points`) and
    cut into runs of consecutive points that the camera sees (in front of it by more than ``min_depth`` and
    inside the image), so a line that leaves the image or passes behind the camera is drawn only where seen.

    Args:
        pts: K polylines: a list of (P_k, 2) arrays / tensors or an array (K, P, 2), metres, ego (x, y).
        rig: the N cameras (per-sample calibration: build the rig from the sample's ``intrinsics`` and
            ``ego_T_cam``).
        height: z of the plane the polylines lie on (m, ego frame; the ground is 0).
        step: resampling distance (m, > 0).
        min_depth: camera depth (m) below which points are not drawn.

    Returns:
        Per camera (rig order), a list of ``(instance index, uv (M, 2) pixels)`` runs with M >= 2.
    """
    if not step > 0:
        raise ValueError(f"project_polylines: step must be positive metres, got {step!r}")
    lines = []
    for k, p in enumerate(list(pts)):
        a = np.asarray(p.detach().cpu().numpy() if isinstance(p, torch.Tensor) else p, dtype=np.float64)
        if a.ndim != 2 or a.shape[1] != 2 or len(a) < 2:
            raise ValueError(f"project_polylines: instance {k} must have shape (P >= 2, 2), got {a.shape}")
        if not np.isfinite(a).all():
            raise ValueError(f"project_polylines: instance {k} contains NaN or inf")
        lines.append(_densify(a, float(step)))
    runs: list[list[tuple[int, np.ndarray]]] = [[] for _ in range(len(rig))]
    if not lines:
        return runs
    sizes = [len(a) for a in lines]
    flat = np.concatenate(lines)
    xyz = torch.from_numpy(np.concatenate([flat, np.full((len(flat), 1), float(height))], 1))
    proj = project_points(xyz, rig.to(dtype=torch.float64), min_depth=min_depth)
    uv, valid = proj.uv.numpy(), proj.valid.numpy()
    starts = np.cumsum([0, *sizes])
    for n in range(len(rig)):
        for k in range(len(lines)):
            ok = valid[n, starts[k] : starts[k + 1]]
            edges = np.flatnonzero(np.diff(np.concatenate([[0], ok.astype(np.int8), [0]])))
            for a, b in zip(edges[::2], edges[1::2]):
                if b - a >= 2:
                    runs[n].append((k, uv[n, starts[k] + a : starts[k] + b]))
    return runs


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


def _view_mask(view_mask: Sequence[bool] | torch.Tensor | None, n: int) -> np.ndarray:
    """(N,) bool, False = missing; None: every view present."""
    mask = (
        np.ones(n, dtype=bool)
        if view_mask is None
        else np.asarray(torch.as_tensor(view_mask).cpu(), dtype=bool)
    )
    if mask.shape != (n,):
        raise ValueError(f"view_mask must have shape ({n},), got {mask.shape}")
    return mask


def _tiles(grid: list[list[int | None]], size: tuple[int, int], gap: int) -> Iterator[tuple[int, int, int]]:
    """``(camera index, top y0, left x0)`` of every filled cell of a mosaic ``grid``
    (:func:`mosaic_layout`) of (h, w) tiles ``gap`` pixels apart, row by row."""
    h, w = size
    for r, row in enumerate(grid):
        for c, i in enumerate(row):
            if i is not None:
                yield i, r * (h + gap), c * (w + gap)


def _canvas(arr: np.ndarray, mask: np.ndarray, grid: list[list[int | None]], gap: int) -> np.ndarray:
    """The (rows * h + (rows - 1) * gap, cols * w + (cols - 1) * gap, 3) uint8 mosaic of the views
    (N, h, w, 3) on white, a missing view's tile black."""
    _, h, w, _ = arr.shape
    rows, cols = len(grid), len(grid[0])
    canvas = np.full((rows * h + (rows - 1) * gap, cols * w + (cols - 1) * gap, 3), 255, dtype=np.uint8)
    for i, y0, x0 in _tiles(grid, (h, w), gap):
        canvas[y0 : y0 + h, x0 : x0 + w] = arr[i] if mask[i] else 0
    return canvas


def _draw_title(ax, name: str, x0: int, y0: int) -> None:
    """The camera's name in the top-left corner of its tile."""
    ax.text(
        x0 + 4,
        y0 + 4,
        name,
        color="white",
        fontsize=7,
        va="top",
        ha="left",
        bbox={"facecolor": "black", "alpha": 0.5, "pad": 1, "linewidth": 0},
    )


def _mark_missing(ax, x0: int, y0: int, size: tuple[int, int]) -> None:
    """A missing view's tile hatched in red and labelled MISSING."""
    h, w = size
    ax.add_patch(
        Rectangle((x0 - 0.5, y0 - 0.5), w, h, fill=False, hatch="//", edgecolor="red", linewidth=1.5)
    )
    ax.text(
        x0 + w / 2,
        y0 + h / 2,
        "MISSING",
        color="red",
        fontsize=11,
        ha="center",
        va="center",
        fontweight="bold",
    )


def camera_mosaic(
    images,
    rig: CameraRig,
    view_mask: Sequence[bool] | torch.Tensor | None = None,
    ax=None,
    layout: str = "surround",
    titles: bool = True,
    gap: int = 4,
    vectors: tuple | None = None,
    linewidth: float = 1.2,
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
        vectors: optional map GT ``(pts, labels)`` in the ego frame (metres, on the ground), projected into
            every available view with :func:`project_polylines` and drawn in the class colours of
            :mod:`safemap_geo.viz.bev`.
        linewidth: width of the projected vectors.

    Returns:
        The axes.
    """
    arr = to_hwc_uint8(images)
    n, h, w, _ = arr.shape
    if n != len(rig):
        raise ValueError(f"images have {n} views but the rig has {len(rig)} cameras")
    mask = _view_mask(view_mask, n)
    grid = mosaic_layout(rig, layout)
    canvas = _canvas(arr, mask, grid, gap)
    if ax is None:
        rows, cols = len(grid), len(grid[0])
        fig = plt.figure(figsize=(cols * w / 100 * 1.2, rows * h / 100 * 1.2), dpi=100)
        ax = fig.add_axes([0, 0, 1, 1])
    ax.imshow(canvas, interpolation="nearest")
    ax.set_axis_off()
    for i, y0, x0 in _tiles(grid, (h, w), gap):
        if titles:
            _draw_title(ax, rig.names[i], x0, y0)
        if not mask[i]:
            _mark_missing(ax, x0, y0, (h, w))
    if vectors is not None:
        _draw_vectors(ax, vectors, rig, grid, mask, (h, w), gap, linewidth)
    return ax


def _draw_vectors(
    ax, vectors, rig: CameraRig, grid, mask: np.ndarray, size: tuple[int, int], gap: int, linewidth: float
) -> None:
    pts, labels = vectors
    pts = list(pts)
    lab = np.asarray(torch.as_tensor(labels).cpu(), dtype=np.int64).reshape(-1)
    if lab.shape[0] != len(pts):
        raise ValueError(f"vectors: {lab.shape[0]} labels for {len(pts)} instances")
    if lab.size and (lab.min() < 0 or lab.max() >= len(CLASS_COLOURS)):
        raise ValueError(
            f"vectors: labels must be in [0, {len(CLASS_COLOURS) - 1}], got {sorted(set(lab.tolist()))}"
        )
    h, w = size
    runs = project_polylines(pts, rig if rig.image_size == (h, w) else rig.resized(h, w))
    limits = ax.get_xlim(), ax.get_ylim()
    for i, y0, x0 in _tiles(grid, size, gap):
        if not mask[i]:
            continue
        for k, uv in runs[i]:
            ax.plot(uv[:, 0] + x0, uv[:, 1] + y0, color=CLASS_COLOURS[lab[k]], linewidth=linewidth)
    ax.set_xlim(*limits[0])
    ax.set_ylim(*limits[1])
