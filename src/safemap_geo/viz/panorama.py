"""G-PVR pictures: reference points drawn over the panorama of the available views."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import matplotlib.pyplot as plt
import numpy as np

__all__ = ["plot_panorama_points"]

_COLOURS = ("tab:red", "tab:blue", "tab:green", "tab:purple")


def plot_panorama_points(
    panorama: np.ndarray,
    segments: Sequence[tuple[str, float, float]],
    points: Mapping[str, np.ndarray],
    centre: float | None = None,
    title: str = "",
    ax=None,
):
    """Draw reference points over a panorama image.

    Args:
        panorama: (H, T, 3) float image in [0, 1] (the available views side by side).
        segments: (camera name, first column, end column) of each view, in panorama *fractions* [0, 1].
        points: label -> (M, 2) reference points, normalised panorama coordinates (x along T, y along H).
        centre: the seam between the missing camera's neighbours, as a fraction of T.
        title: axes title.
        ax: matplotlib axes (default: a new figure).

    Returns:
        The matplotlib figure.
    """
    if ax is None:
        _, ax = plt.subplots(figsize=(12, 2.2))
    h, t = panorama.shape[:2]
    ax.imshow(np.clip(panorama, 0, 1), extent=(0, 1, 1, 0), aspect="auto")
    for name, a, b in segments:
        ax.axvline(a, color="white", lw=0.8)
        ax.text(
            (a + b) / 2,
            0.04,
            name.replace("CAM_", ""),
            color="white",
            ha="center",
            va="top",
            fontsize=7,
            bbox={"facecolor": "black", "alpha": 0.5, "pad": 1, "linewidth": 0},
        )
    if centre is not None:
        ax.axvline(centre, color="yellow", lw=0.8, ls=":")
    for colour, (label, p) in zip(_COLOURS, points.items()):
        p = np.asarray(p).reshape(-1, 2)
        ax.scatter(p[:, 0], p[:, 1], s=3, c=colour, alpha=0.5, linewidths=0, label=label, zorder=3)
    ax.set_xlim(0, 1)
    ax.set_ylim(1, 0)
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(title, fontsize=8)
    if points:
        ax.legend(loc="lower right", fontsize=7, markerscale=4)
    return ax.figure
