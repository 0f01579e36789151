"""Result plots: missing views, mAP against the number of missing views, corruption heat maps (PNG).

Rows are those of :mod:`~safemap_geo.eval.aggregate` (rows sharing (model, condition) are averaged). Plots use
matplotlib's Agg canvas (no pyplot, no display) and return ``None`` when the rows hold no condition of their
kind.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .aggregate import aggregate_rows, means_by_kind, row_models, validate_rows
from .conditions import SEVERITIES, parse_condition

__all__ = ["plot_corruptions", "plot_missing_views", "plot_random_k"]


def _figure(width: float, height: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=120, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    return path


def _colours(n: int) -> list:
    from matplotlib import colormaps

    cmap = colormaps["tab10"]
    return [cmap(i % 10) for i in range(n)]


def _models_with(
    rows: Sequence[Mapping[str, Any]], kind: str
) -> tuple[dict[tuple[str, str], dict[str, Any]], list[str]]:
    """The validated rows averaged per (model, condition), and the models (first-seen order) that have a
    condition of ``kind``."""
    rows = validate_rows(rows)
    agg = aggregate_rows(rows)
    return agg, [m for m in row_models(rows) if means_by_kind(agg, m)[kind]]


def _condition_args(agg: Mapping[tuple[str, str], Any], kind: str) -> list[str]:
    """The arguments (view, corruption name) of the conditions of ``kind``, first-seen order."""
    return list(dict.fromkeys(parse_condition(c).arg for (_, c) in agg if parse_condition(c).kind == kind))


def plot_missing_views(rows: Sequence[Mapping[str, Any]], path: str | Path) -> Path | None:
    """Bars of mAP (%) per missing view, one bar per model, each model's full-view mAP dashed."""
    agg, models = _models_with(rows, "missing")
    if not models:
        return None
    views = _condition_args(agg, "missing")
    fig = _figure(max(6.0, 1.1 * len(views) + 2), 4.0)
    ax = fig.add_subplot()
    width = 0.8 / len(models)
    for i, (model, colour) in enumerate(zip(models, _colours(len(models)))):
        k = means_by_kind(agg, model)
        x = np.arange(len(views)) + (i - (len(models) - 1) / 2) * width
        ax.bar(x, [100 * k["missing"].get(v, np.nan) for v in views], width, label=model, color=colour)
        if k["full"] is not None:
            ax.axhline(100 * k["full"], color=colour, linestyle="--", linewidth=1)
    ax.set_xticks(np.arange(len(views)), views, rotation=30, ha="right")
    ax.set_ylabel("mAP (%) with the view missing")
    ax.set_title("Missing single view (dashed: all views)")
    ax.legend(fontsize=8)
    return _save(fig, path)


def plot_random_k(rows: Sequence[Mapping[str, Any]], path: str | Path) -> Path | None:
    """mAP (%) against the number of missing views: ``random:k`` (k = 0 from ``full``) per model, and the mean
    of the single missing views as a marker at k = 1."""
    agg, models = _models_with(rows, "random")
    if not models:
        return None
    fig = _figure(6.0, 4.0)
    ax = fig.add_subplot()
    ticks: set[int] = set()
    for model, colour in zip(models, _colours(len(models))):
        k = means_by_kind(agg, model)
        pts = dict(k["random"])
        if k["full"] is not None:
            pts.setdefault(0, k["full"])
        ks = sorted(pts)
        ticks.update(ks)
        ax.plot(ks, [100 * pts[n] for n in ks], marker="o", color=colour, label=model)
        if k["missing"]:
            ax.plot([1], [100 * np.mean(list(k["missing"].values()))], marker="x", color=colour, linestyle="")
    ax.set_xticks(sorted(ticks))
    ax.set_xlabel("number of missing views")
    ax.set_ylabel("mAP (%)")
    ax.set_title("mAP vs missing views (x: mean over single views)")
    ax.legend(fontsize=8)
    return _save(fig, path)


def plot_corruptions(rows: Sequence[Mapping[str, Any]], path: str | Path) -> Path | None:
    """Heat map of mAP (%) per corruption x severity, one panel per model."""
    agg, models = _models_with(rows, "corruption")
    if not models:
        return None
    names = _condition_args(agg, "corruption")
    fig = _figure(2.6 * len(models) + 1.5, 0.45 * len(names) + 1.6)
    axes = fig.subplots(1, len(models), squeeze=False)[0]
    image = None
    for ax, model in zip(axes, models):
        corr = means_by_kind(agg, model)["corruption"]
        grid = np.array([[100 * corr.get(n, {}).get(s, np.nan) for s in SEVERITIES] for n in names])
        image = ax.imshow(grid, vmin=0, vmax=100, cmap="viridis", aspect="auto")
        for (r, c), v in np.ndenumerate(grid):
            if np.isfinite(v):
                ax.text(c, r, f"{v:.1f}", ha="center", va="center", fontsize=7, color="w" if v < 60 else "k")
        ax.set_xticks(range(len(SEVERITIES)), SEVERITIES, fontsize=8)
        ax.set_yticks(range(len(names)), names if ax is axes[0] else [""] * len(names), fontsize=8)
        ax.set_title(model, fontsize=9)
    fig.colorbar(image, ax=list(axes), label="mAP (%)", shrink=0.9)
    return _save(fig, path)
