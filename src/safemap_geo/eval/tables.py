"""Result tables: rows and summaries as markdown, rows as CSV, an evaluation result as plain text.

Rows are those of :mod:`~safemap_geo.eval.aggregate`; tables print percentages, CSV keeps fractions.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Mapping, Sequence
from typing import Any

from .aggregate import SPREAD_KEYS, aggregate_rows, condition_order, row_models, validate_rows

__all__ = [
    "format_metrics",
    "further_metrics_markdown",
    "md_table",
    "metric_label",
    "provenance",
    "rows_to_csv",
    "rows_to_markdown",
    "summary_to_markdown",
]


def _pct(v: float | None, digits: int = 1) -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{100.0 * v:.{digits}f}"


def md_table(header: Sequence[str], body: Sequence[Sequence[str]], left: int = 1) -> str:
    """Markdown table; the first ``left`` columns are left-aligned, the others right-aligned."""
    lines = ["| " + " | ".join(header) + " |"]
    lines.append("|" + "|".join([":---"] * left + ["---:"] * (len(header) - left)) + "|")
    lines += ["| " + " | ".join(r) + " |" for r in body]
    return "\n".join(lines)


def rows_to_markdown(rows: Sequence[Mapping[str, Any]]) -> str:
    """Markdown: a pivot of mAP (%) with conditions as rows and models as columns (``mean ± std (n)`` when
    several runs share a cell), then per-class AP (%) per model and condition."""
    rows = validate_rows(rows)
    if not rows:
        return "_no results_\n"
    agg = aggregate_rows(rows)
    models = row_models(rows)
    conds = condition_order(r["condition"] for r in rows)

    def cell(model: str, cond: str) -> str:
        v = agg.get((model, cond))
        if v is None:
            return "-"
        return _pct(v["mAP"]) + (f" ± {_pct(v['std'])} ({v['n']})" if v["n"] > 1 else "")

    pivot = md_table(["condition", *models], [[c, *(cell(m, c) for m in models)] for c in conds])
    classes = list(dict.fromkeys(c for r in rows for c in r["AP"]))
    body = []
    for m in models:
        for c in conds:
            if (m, c) in agg:
                v = agg[(m, c)]
                body.append([m, c, _pct(v["mAP"]), *(_pct(v["AP"].get(k)) for k in classes)])
    labels = {(r["model"], r["condition"]): metric_label(r) for r in reversed(rows)}
    named = any(labels.values())
    if named:  # every row names its metric, threshold set and range
        body = [[*b[:2], labels[(b[0], b[1])] or "-", *b[2:]] for b in body]
    head = ["model", "condition", *(["metric"] if named else []), "mAP", *classes]
    per_class = md_table(head, body, left=3 if named else 2)
    source = provenance(rows)
    source = f"{source}\n\n" if source else ""
    sets = sorted({v for v in labels.values() if v})
    scored = f"Scored with {'; '.join(sets)}.\n\n" if sets else ""
    further = further_metrics_markdown(rows)
    return f"### mAP (%)\n\n{source}{scored}{pivot}\n\n### AP per class (%)\n\n{per_class}\n" + (
        f"\n{further}" if further else ""
    )


def metric_label(row: Mapping[str, Any]) -> str:
    """``<metric> <threshold set> <range>`` of a row (e.g. ``chamfer maptr 60x30``), empty for rows that name
    none (reports written before rows named them)."""
    parts = [str(row[k]) for k in ("metric", "thresholds", "range") if row.get(k)]
    return " ".join(parts)


def further_metrics_markdown(rows: Sequence[Mapping[str, Any]]) -> str:
    """Markdown of the rows' further metrics (``metrics``: IoU AP, Chamfer AP, C-mAP), one line per row and
    metric with its threshold set; empty when no row has any."""
    lines = [(r, name, m) for r in rows for name, m in (r.get("metrics") or {}).items()]
    if not lines:
        return ""
    classes = list(dict.fromkeys(c for _, _, m in lines for c in m.get("AP", {})))
    body = [
        [
            str(r["model"]),
            str(r["condition"]),
            f"{name} {m.get('thresholds', '?')}" + (f" {r['range']}" if r.get("range") else ""),
            _pct(m.get("mAP")),
            *(_pct(m.get(k)) for k in ("mAP@0.5", "mAP@0.75", "mAP_same_predictions")),
            *(_pct(m.get("AP", {}).get(c)) for c in classes),
        ]
        for r, name, m in lines
    ]
    head = ["model", "condition", "metric", "mAP", "mAP@0.5", "mAP@0.75", "mAP same preds", *classes]
    note = (
        "C-mAP (`cmap`): MapTracker's consistency-aware mAP of the predictions above its score threshold; "
        "`mAP same preds` is their mAP without the consistency rule.\n\n"
        if any(name == "cmap" for _, name, _ in lines)
        else ""
    )
    return f"### Further metrics (%)\n\n{note}{md_table(head, body, left=3)}\n"


def provenance(rows: Sequence[Mapping[str, Any]]) -> str:
    """One line naming, per model, the split its rows were scored on (and the scenes' data seed) and the
    checkpoint (``last``/``best``, step).

    Empty when the rows carry none of ``split`` / ``checkpoint`` / ``step`` (reports written before they did).
    """
    per_model: dict[str, list[str]] = {}
    for r in rows:
        if not any(k in r for k in ("split", "checkpoint", "step")):
            continue
        parts = [f"split `{r.get('split', '?')}`", f"checkpoint `{r.get('checkpoint', '?')}`"]
        if "data_seed" in r:
            parts[0] += f" (data seed {r['data_seed']})"
        if "step" in r:
            parts[-1] += f" (step {r['step']})"
        text = ", ".join(parts)
        if text not in per_model.setdefault(str(r["model"]), []):
            per_model[str(r["model"])].append(text)
    if not per_model:
        return ""
    return "Scored on: " + "; ".join(f"{m}: {' / '.join(v)}" for m, v in per_model.items()) + "."


def summary_to_markdown(summary: Mapping[str, Mapping[str, Any]]) -> str:
    """Markdown table of :func:`summarize`'s output, one row per model (percentages; ``mean ± std`` over the
    seeds and a ``seeds`` column when a model was run with several seeds)."""
    header = [
        "model",
        "full",
        "missing mean",
        "missing mRR",
        "persistent mean",
        "random mean",
        "corr. mRR",
        "corr. mCE",
    ]
    seeded = any(s.get("seeds") for s in summary.values())

    def cell(s: Mapping[str, Any], key: str) -> str:
        std = (s.get("std") or {}).get(key)
        return _pct(s.get(key)) + (f" ± {_pct(std)}" if std is not None and s.get(key) is not None else "")

    body = [
        [m, *(cell(s, k) for k in SPREAD_KEYS)] + ([str(len(s.get("seeds") or []) or 1)] if seeded else [])
        for m, s in summary.items()
    ]
    return "### Robustness summary (%)\n\n" + md_table(header + (["seeds"] if seeded else []), body) + "\n"


def rows_to_csv(rows: Sequence[Mapping[str, Any]]) -> str:
    """CSV: ``model, condition, mAP, AP_<class>..., <extra keys>`` (one line per row, fractions)."""
    rows = validate_rows(rows)
    classes = list(dict.fromkeys(c for r in rows for c in r["AP"]))
    extras = sorted({k for r in rows for k in r} - {"model", "condition", "mAP", "AP"})
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(["model", "condition", "mAP", *(f"AP_{c}" for c in classes), *extras])
    for r in rows:
        extra = [
            r.get(k, "") if isinstance(r.get(k, ""), str | int | float) else json.dumps(r[k]) for k in extras
        ]
        writer.writerow(
            [r["model"], r["condition"], r["mAP"], *(r["AP"].get(c, "") for c in classes), *extra]
        )
    return buf.getvalue()


def format_metrics(result: Mapping[str, Any]) -> str:
    """Plain-text table of :func:`safemap_geo.eval.chamfer_ap.evaluate`'s result (APs in %)."""
    thr = list(result["thresholds"])
    header = ["class", "GT", "pred", *(f"AP@{t:g}" for t in thr), "AP"]
    title = f"{result['metric']} AP, thresholds {result['threshold_set']}" if "metric" in result else ""
    body = []
    for name in result["class_names"]:
        aps = [result["AP_thr"][name][t] for t in thr]
        body.append(
            [
                name,
                str(result["num_gts"][name]),
                str(result["num_preds"][name]),
                *(_pct(a) for a in aps),
                _pct(result["AP"][name]),
            ]
        )
    body.append(["mAP", "", "", *(_pct(result["mAP_thr"][t]) for t in thr), _pct(result["mAP"])])
    widths = [max(len(r[i]) for r in [header, *body]) for i in range(len(header))]
    fmt = lambda r: "  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths)))  # noqa: E731
    rule = "-" * len(fmt(header))
    table = [fmt(header), rule, *map(fmt, body[:-1]), rule, fmt(body[-1])]
    return "\n".join([title, *table] if title else table)
