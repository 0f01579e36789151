"""Gallery figures: samples (camera mosaic + BEV ground truth) and a corruption grid.

Both take plain tensors and dicts (no data-set objects), so any producer of samples can use them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib.pyplot as plt  # noqa: E402
import torch  # noqa: E402

from safemap_geo.geometry import CameraRig  # noqa: E402
from safemap_geo.geometry.bev_grid import WINDOW  # noqa: E402
from safemap_geo.viz.bev import plot_bev_vectors  # noqa: E402
from safemap_geo.viz.mosaic import camera_mosaic, mosaic_layout  # noqa: E402

__all__ = ["sample_gallery", "corruption_gallery"]


def _save(fig, path: str | Path | None, dpi: int):
    if path is not None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=dpi)
    return fig


def sample_gallery(
    samples: Sequence[Mapping],
    rig: CameraRig,
    path: str | Path | None = None,
    dpi: int = 100,
    window=WINDOW,
):
    """One row per sample: its camera mosaic and its BEV ground truth.

    Args:
        samples: dicts with ``images`` (N, 3, H, W), ``gt_pts``, ``gt_labels`` and optional ``view_mask``,
            ``meta``.
        rig: the rig of the images.
        path: PNG to write (optional).
        dpi: resolution of the saved PNG.
        window: BEV plot window.

    Returns:
        The matplotlib figure (close it when done).
    """
    if len(samples) == 0:
        raise ValueError("sample_gallery: need at least one sample")
    h, w = rig.image_size
    grid = mosaic_layout(rig)
    mw, mh = len(grid[0]) * w, len(grid) * h
    row_h = max(2.4, mh / 100.0)
    fig = plt.figure(figsize=(mw / 100.0 + row_h * 0.6, row_h * len(samples)), dpi=dpi)
    frac = (mw / 100.0) / (mw / 100.0 + row_h * 0.6)
    for r, s in enumerate(samples):
        top = 1.0 - (r + 1) / len(samples)
        ax_m = fig.add_axes([0.0, top + 0.01, frac - 0.01, 1.0 / len(samples) - 0.02])
        camera_mosaic(s["images"], rig, view_mask=s.get("view_mask"), ax=ax_m)
        ax_b = fig.add_axes([frac + 0.03, top + 0.04, 1.0 - frac - 0.05, 1.0 / len(samples) - 0.06])
        meta = s.get("meta", {})
        title = f"{meta.get('split', '')} #{meta.get('index', r)}" if meta else None
        plot_bev_vectors(s["gt_pts"], s["gt_labels"], ax=ax_b, window=window, title=title, legend=(r == 0))
        ax_b.tick_params(labelsize=6)
        ax_b.set_xlabel("")
        ax_b.set_ylabel("")
    return _save(fig, path, dpi)


def corruption_gallery(
    results: Mapping[tuple[str, str], tuple[torch.Tensor, torch.Tensor]],
    rig: CameraRig,
    clean: torch.Tensor | None = None,
    path: str | Path | None = None,
    dpi: int = 100,
):
    """A grid of corrupted versions of one sample: one row per corruption, one column per severity.

    Args:
        results: ``{(name, severity): (images (N, 3, H, W), view_mask (N,))}``.
        rig: the rig of the images.
        clean: optional clean images (N, 3, H, W), drawn as a first row.
        path: PNG to write (optional).
        dpi: resolution of the saved PNG.

    Returns:
        The matplotlib figure.
    """
    if not results:
        raise ValueError("corruption_gallery: results is empty")
    names = list(dict.fromkeys(k[0] for k in results))
    sevs = list(dict.fromkeys(k[1] for k in results))
    rows = names if clean is None else ["clean", *names]
    h, w = rig.image_size
    grid = mosaic_layout(rig)
    cell_w, cell_h = len(grid[0]) * w / 200.0, len(grid) * h / 200.0
    fig, axes = plt.subplots(
        len(rows),
        len(sevs),
        figsize=(cell_w * len(sevs), (cell_h + 0.25) * len(rows)),
        dpi=dpi,
        squeeze=False,
    )
    for r, name in enumerate(rows):
        for c, sev in enumerate(sevs):
            ax = axes[r][c]
            if name == "clean":
                if c == 0:
                    camera_mosaic(clean, rig, ax=ax, titles=False)
                    ax.set_title("clean", fontsize=8)
                else:
                    ax.set_axis_off()
                continue
            if (name, sev) not in results:
                ax.set_axis_off()
                continue
            images, mask = results[(name, sev)]
            camera_mosaic(images, rig, view_mask=mask, ax=ax, titles=False)
            ax.set_title(f"{name} / {sev}", fontsize=8)
    fig.tight_layout(pad=0.3)
    return _save(fig, path, dpi)
