"""Result reports: rows of (model, condition, mAP, per-class AP) -> JSON, markdown, CSV and PNG files.

A *row* is a dict ``{"model": str, "condition": str, "mAP": float, "AP": {class: float}}``; extra keys are
allowed and kept (e.g. ``"seed"``, ``"run"``). APs are fractions in [0, 1]; tables print percentages.
Conditions are strings:

- ``full``: every view;
- ``missing:<CAMERA_NAME>``: that view missing;
- ``random:<k>``: k random views missing;
- ``corruption:<name>:<severity>``: a MapBench corruption, severity in ``easy`` / ``moderate`` / ``hard``.

Rows sharing (model, condition) (seeds, runs) are averaged in summaries, tables and plots. ``report.json`` is
``{"results": rows, "summary": summarize(rows)}``. Plots use matplotlib's Agg canvas (no pyplot, no display)
and return ``None`` when the rows hold no condition of their kind.

The pieces live by concern: :mod:`~safemap_geo.eval.aggregate` (validation, summaries, loading and
gathering), :mod:`~safemap_geo.eval.tables` (markdown, CSV), :mod:`~safemap_geo.eval.plots` (PNG); this
module writes reports and re-exports them all.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from safemap_geo.utils.io import atomic_write_text

from .aggregate import BASELINE, gather_reports, load_report, summarize, validate_rows
from .conditions import SEVERITIES, Condition, parse_condition
from .io import jsonable
from .plots import plot_corruptions, plot_missing_views, plot_random_k
from .tables import format_metrics, provenance, rows_to_csv, rows_to_markdown, summary_to_markdown

__all__ = [
    "BASELINE",
    "SEVERITIES",
    "Condition",
    "format_metrics",
    "gather_reports",
    "load_report",
    "parse_condition",
    "plot_corruptions",
    "plot_missing_views",
    "plot_random_k",
    "provenance",
    "rows_to_csv",
    "rows_to_markdown",
    "summarize",
    "summary_to_markdown",
    "validate_rows",
    "write_json_atomic",
    "write_report",
]


def write_json_atomic(path: str | Path, data: Any) -> Path:
    """Write strict JSON (NaN/inf -> null, numpy -> Python) through a temporary file and ``os.replace``."""
    return atomic_write_text(path, json.dumps(jsonable(data), indent=2, allow_nan=False) + "\n")


def write_report(
    rows: Sequence[Mapping[str, Any]],
    out_dir: str | Path,
    summary: Mapping[str, Any] | None = None,
    stem: str = "report",
    plots: bool = False,
) -> dict[str, Path]:
    """Write ``<stem>.json`` (``{"results": rows, "summary": ...}``), ``<stem>.md`` and ``<stem>.csv``.

    Args:
        rows: result rows (validated).
        out_dir: directory, created if needed.
        summary: defaults to :func:`summarize` of the rows.
        stem: file name stem.
        plots: also write ``<stem>_missing_views.png``, ``<stem>_random_k.png`` and ``<stem>_corruptions.png``
            for the conditions present.

    Returns:
        {"json": path, "md": path, "csv": path, and "missing_views" / "random_k" / "corruptions" for plots
        written}. Every file is written atomically (temporary file + ``os.replace``).
    """
    rows = validate_rows(rows)
    out_dir = Path(out_dir)
    summary = summarize(rows) if summary is None else summary
    paths = {"json": write_json_atomic(out_dir / f"{stem}.json", {"results": rows, "summary": summary})}
    md = rows_to_markdown(rows)
    if summary and all(isinstance(v, Mapping) and "full" in v for v in summary.values()):
        md += "\n" + summary_to_markdown(summary)
    paths["md"] = atomic_write_text(out_dir / f"{stem}.md", md)
    paths["csv"] = atomic_write_text(out_dir / f"{stem}.csv", rows_to_csv(rows))
    if plots:
        for name, fn in (
            ("missing_views", plot_missing_views),
            ("random_k", plot_random_k),
            ("corruptions", plot_corruptions),
        ):
            p = fn(rows, out_dir / f"{stem}_{name}.png")
            if p is not None:
                paths[name] = p
    return paths
