"""Bird's-eye-view plots of map vectors (ground truth or predictions) with class colours.

Orientation: forward (ego +x) up the page and left (ego +y) on the left, the map window as the frame.
Colours follow MapTR's pictures: divider orange, ped_crossing blue, boundary green.
"""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from safemap_geo.geometry.bev_grid import WINDOW  # noqa: E402
from safemap_geo.utils.conventions import CLASSES as CLASS_NAMES  # noqa: E402

__all__ = ["CLASS_NAMES", "CLASS_COLOURS", "plot_bev_vectors"]

CLASS_COLOURS: tuple[str, ...] = ("orange", "tab:blue", "tab:green")


def _as_list(pts) -> list[np.ndarray]:
    if isinstance(pts, torch.Tensor):
        pts = pts.detach().cpu().numpy()
    if isinstance(pts, np.ndarray):
        if pts.ndim != 3 or pts.shape[-1] != 2:
            raise ValueError(f"pts as an array must have shape (K, P, 2), got {pts.shape}")
        return list(pts.astype(np.float64))
    out = []
    for k, p in enumerate(pts):
        a = np.asarray(p.detach().cpu().numpy() if isinstance(p, torch.Tensor) else p, dtype=np.float64)
        if a.ndim != 2 or a.shape[1] != 2:
            raise ValueError(f"instance {k} must have shape (P, 2), got {a.shape}")
        out.append(a)
    return out


def plot_bev_vectors(
    pts,
    labels,
    ax=None,
    window=WINDOW,
    scores=None,
    score_threshold: float = 0.0,
    title: str | None = None,
    linewidth: float = 2.0,
    show_points: bool = True,
    legend: bool = True,
    class_names: Sequence[str] = CLASS_NAMES,
    colours: Sequence[str] = CLASS_COLOURS,
):
    """Plot map instances in the ego frame.

    Args:
        pts: K instances: a list of (P_k, 2) arrays/tensors or an array (K, P, 2); metres, (x, y) ego frame.
        labels: (K,) class indices.
        ax: axes to draw into (default: a new figure).
        window: ``((x_min, x_max), (y_min, y_max))`` metres, the plot limits.
        scores: optional (K,) confidences; instances below ``score_threshold`` are skipped and the rest are
            drawn with opacity growing with the score.
        title: axes title.
        linewidth, show_points, legend: styling.
        class_names, colours: per-class names and matplotlib colours.

    Returns:
        The axes.
    """
    inst = _as_list(pts)
    lab = np.asarray(
        torch.as_tensor(labels).cpu() if isinstance(labels, torch.Tensor) else labels, dtype=np.int64
    )
    lab = lab.reshape(-1)
    if lab.shape[0] != len(inst):
        raise ValueError(f"labels has {lab.shape[0]} entries for {len(inst)} instances")
    if lab.size and (lab.min() < 0 or lab.max() >= len(colours)):
        raise ValueError(f"labels must be in [0, {len(colours) - 1}], got {sorted(set(lab.tolist()))}")
    sc = None
    if scores is not None:
        sc = np.asarray(
            torch.as_tensor(scores).detach().cpu() if isinstance(scores, torch.Tensor) else scores, float
        )
        sc = sc.reshape(-1)
        if sc.shape[0] != len(inst):
            raise ValueError(f"scores has {sc.shape[0]} entries for {len(inst)} instances")
    (x0, x1), (y0, y1) = window
    if ax is None:
        fig = plt.figure(figsize=(3.2, 5.6), dpi=100)
        ax = fig.add_subplot(1, 1, 1)
    for k, (p, c) in enumerate(zip(inst, lab)):
        alpha = 1.0
        if sc is not None:
            if sc[k] < score_threshold:
                continue
            alpha = float(np.clip(0.25 + 0.75 * sc[k], 0.25, 1.0))
        ax.plot(p[:, 1], p[:, 0], color=colours[c], linewidth=linewidth, alpha=alpha)
        if show_points:
            ax.scatter(p[:, 1], p[:, 0], color=colours[c], s=4, alpha=alpha, zorder=3)
    ax.add_patch(Rectangle((-0.95, -1.0), 1.9, 4.8, facecolor="lightgrey", edgecolor="black", linewidth=0.8))
    ax.set_xlim(y1, y0)  # +y (left) on the left
    ax.set_ylim(x0, x1)  # +x (forward) up
    ax.set_aspect("equal")
    ax.set_xlabel("y (m, left +)")
    ax.set_ylabel("x (m, forward +)")
    if title:
        ax.set_title(title, fontsize=9)
    if legend:
        handles = [
            Line2D([0], [0], color=colours[i], lw=2, label=class_names[i]) for i in range(len(class_names))
        ]
        ax.legend(handles=handles, loc="lower right", fontsize=6, framealpha=0.7)
    return ax


def bev_comparison_figure(
    gt, pred, window=WINDOW, score_threshold: float = 0.3, title: str = "", dpi: int = 100
):
    """A matplotlib Figure (no pyplot state): ground truth (left) and predictions above ``score_threshold``.

    Args:
        gt: ``{"pts", "labels"}`` of the GT instances (metres).
        pred: ``{"pts", "labels", "scores"}`` of the predictions (metres).
        window: the plot limits ``((x_min, x_max), (y_min, y_max))``.
        score_threshold: predictions drawn from this confidence up.
        title: figure title.
        dpi: resolution.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.0, 5.8), dpi=dpi, layout="constrained")
    FigureCanvasAgg(fig)
    ax_gt, ax_pred = fig.subplots(1, 2)
    plot_bev_vectors(gt["pts"], gt["labels"], ax=ax_gt, window=window, title="ground truth", legend=False)
    plot_bev_vectors(
        pred["pts"],
        pred["labels"],
        ax=ax_pred,
        window=window,
        scores=pred["scores"],
        score_threshold=score_threshold,
        title=f"prediction (score >= {score_threshold:g})",
    )
    if title:
        fig.suptitle(title, fontsize=9)
    return fig
