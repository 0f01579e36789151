"""Result tables and plots: rows of (model, condition, mAP, per-class AP) -> JSON, markdown, CSV, PNG.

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
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from safemap_geo.utils.io import atomic_write_text

from .conditions import SEVERITIES, Condition, parse_condition
from .io import _jsonable
from .robustness import corruption_error, missing_view_summary, resilience_rate

__all__ = [
    "SEVERITIES",
    "Condition",
    "format_metrics",
    "gather_reports",
    "load_report",
    "parse_condition",
    "plot_corruptions",
    "plot_missing_views",
    "plot_random_k",
    "rows_to_csv",
    "rows_to_markdown",
    "summarize",
    "summary_to_markdown",
    "validate_rows",
    "write_json_atomic",
    "write_report",
]

BASELINE = "baseline"


def _fraction(value: Any, what: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be a number, got {value!r}") from None
    if not (math.isfinite(v) and 0.0 <= v <= 1.0):
        raise ValueError(f"{what} must be a fraction in [0, 1], got {value!r}")
    return v


def validate_rows(rows: Iterable[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Check rows and return copies with float mAP / AP (extra keys kept).

    Raises:
        ValueError: naming the row, for a missing model/condition/mAP, an unknown condition, or a non-fraction.
    """
    out = []
    for i, row in enumerate(rows):
        if not isinstance(row, Mapping):
            raise ValueError(f"row {i}: expected a dict, got {type(row).__name__}")
        missing = [k for k in ("model", "condition", "mAP") if k not in row]
        if missing:
            raise ValueError(f"row {i}: missing key(s) {missing}")
        if not isinstance(row["model"], str) or not row["model"]:
            raise ValueError(f"row {i}: 'model' must be a non-empty string, got {row['model']!r}")
        try:
            parse_condition(row["condition"])
        except ValueError as exc:
            raise ValueError(f"row {i}: {exc}") from None
        ap = row.get("AP", {})
        if not isinstance(ap, Mapping):
            raise ValueError(f"row {i}: 'AP' must be a {{class: AP}} dict")
        new = dict(row)
        new["mAP"] = _fraction(row["mAP"], f"row {i}: mAP")
        new["AP"] = {str(k): _fraction(v, f"row {i}: AP[{k!r}]") for k, v in ap.items()}
        out.append(new)
    return out


# ------------------------------------------------------------------------------------------- aggregation


def _aggregate(rows: Sequence[Mapping[str, Any]]) -> dict[tuple[str, str], dict[str, Any]]:
    """(model, condition) -> {"mAP": mean, "std": std, "n": count, "AP": {class: mean}}, first-seen order."""
    groups: dict[tuple[str, str], list[Mapping[str, Any]]] = {}
    for row in rows:
        groups.setdefault((row["model"], row["condition"]), []).append(row)
    out = {}
    for key, group in groups.items():
        maps = np.array([r["mAP"] for r in group])
        classes = list(dict.fromkeys(c for r in group for c in r.get("AP", {})))
        ap = {c: float(np.mean([r["AP"][c] for r in group if c in r.get("AP", {})])) for c in classes}
        out[key] = {"mAP": float(maps.mean()), "std": float(maps.std()), "n": len(group), "AP": ap}
    return out


def _models(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    return list(dict.fromkeys(r["model"] for r in rows))


def _condition_order(conditions: Iterable[str]) -> list[str]:
    """full, missing:* (first-seen order), random:k (by k), corruption:* (first-seen name, severity order)."""
    conds = list(dict.fromkeys(conditions))
    parsed = {c: parse_condition(c) for c in conds}
    first_seen = {c: i for i, c in enumerate(conds)}
    names = list(dict.fromkeys(p.arg for p in parsed.values() if p.kind == "corruption"))
    kind_rank = {"full": 0, "missing": 1, "persistent": 1.5, "random": 2, "persistent-random": 2.5, "corruption": 3}

    def key(c: str) -> tuple:
        p = parsed[c]
        if p.kind in ("random", "persistent-random"):
            return (kind_rank[p.kind], p.arg, 0)
        if p.kind == "corruption":
            return (3, names.index(p.arg), SEVERITIES.index(p.severity))
        return (kind_rank[p.kind], first_seen[c], 0)

    return sorted(conds, key=key)


def _by_kind(agg: Mapping[tuple[str, str], Mapping[str, Any]], model: str) -> dict[str, Any]:
    """One model's mean mAPs split by condition kind."""
    out: dict[str, Any] = {"full": None, "missing": {}, "persistent": {}, "random": {}, "corruption": {}}
    for (m, cond), v in agg.items():
        if m != model:
            continue
        p = parse_condition(cond)
        if p.kind == "full":
            out["full"] = v["mAP"]
        elif p.kind == "missing":
            out["missing"][p.arg] = v["mAP"]
        elif p.kind == "random":
            out["random"][p.arg] = v["mAP"]
        elif p.kind == "persistent":
            out["persistent"][p.arg] = v["mAP"]
        elif p.kind == "persistent-random":
            pass  # per-row only (the report tables); no summary number
        else:
            out["corruption"].setdefault(p.arg, {})[p.severity] = v["mAP"]
    return out


def summarize(rows: Sequence[Mapping[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per-model robustness summary.

    Returns:
        {model: {"full": mAP, "missing": {cam: mAP}, "missing_mean", "missing_mRR", "random": {k: mAP},
        "random_mean", "corruption": {name: {severity: mAP}}, "corruption_mRR", "corruption_mCE", "runs"}}
        with fractions; an entry is ``None`` when its conditions are absent. ``corruption_mCE`` is measured
        against the model named ``baseline`` (over the corruptions and severities both have), when present.
        Keys of ``random`` are strings (JSON-safe). When a model's rows carry two or more ``seed`` values (the
        training seed), each seed is summarised alone, its numbers are means over the seeds that have them, and
        ``"seeds"`` / ``"std"`` (the standard deviation of each number over the seeds) are added.
    """
    rows = validate_rows(rows)
    agg = _aggregate(rows)
    kinds = {m: _by_kind(agg, m) for m in _models(rows)}
    base = kinds.get(BASELINE)
    base_rows = [r for r in rows if r["model"] == BASELINE]
    out = {}
    for model, k in kinds.items():
        full = k["full"]
        s: dict[str, Any] = {"full": full, "runs": sum(1 for r in rows if r["model"] == model)}
        s["missing"] = k["missing"] or None
        s["missing_mean"] = s["missing_mRR"] = None
        if k["missing"]:
            mv = missing_view_summary(k["missing"], full if full else None)
            s["missing_mean"], s["missing_mRR"] = mv["mean"], mv["mRR"]
        s["persistent"] = k["persistent"] or None
        s["persistent_mean"] = float(np.mean(list(k["persistent"].values()))) if k["persistent"] else None
        s["random"] = {str(n): v for n, v in sorted(k["random"].items())} or None
        s["random_mean"] = float(np.mean(list(k["random"].values()))) if k["random"] else None
        s["corruption"] = k["corruption"] or None
        s["corruption_mRR"] = s["corruption_mCE"] = None
        corr = {n: [lv[sev] for sev in SEVERITIES if sev in lv] for n, lv in k["corruption"].items()}
        if corr and full:
            s["corruption_mRR"] = float(np.mean([resilience_rate(v, full) for v in corr.values()]))
        if corr and base is not None and base["corruption"]:
            ces = []
            for name, levels in k["corruption"].items():
                common = [sev for sev in SEVERITIES if sev in levels and sev in base["corruption"].get(name, {})]
                if common:
                    ces.append(
                        corruption_error([levels[v] for v in common], [base["corruption"][name][v] for v in common])
                    )
            s["corruption_mCE"] = float(np.mean(ces)) if ces else None
        s.update(_seed_spread([r for r in rows if r["model"] == model], base_rows))
        out[model] = s
    return out


_SPREAD_KEYS = ("full", "missing_mean", "missing_mRR", "persistent_mean", "random_mean", "corruption_mRR",
                "corruption_mCE")


def _seed_spread(model_rows: Sequence[Mapping[str, Any]], base_rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """``{"seeds": [...], "std": {key: std over seeds}}`` when the rows carry two or more ``seed`` values.

    Each seed's rows are summarised on their own (the CE reference rows shared); every summary number becomes
    the mean over the seeds that have it (so a corruption mRR measured on one seed uses that seed's full-view
    mAP) and ``std`` its population standard deviation over the seeds (None unless every seed has it).
    """
    seeds = sorted({r["seed"] for r in model_rows if r.get("seed") is not None}, key=str)
    if len(seeds) < 2:
        return {}
    model = model_rows[0]["model"]
    per_seed = []
    for seed in seeds:
        sub = [r for r in model_rows if r.get("seed") == seed]
        extra = [] if model == BASELINE else list(base_rows)
        per_seed.append(summarize(sub + extra)[model])
    std, means = {}, {}
    for key in _SPREAD_KEYS:
        vals = [p[key] for p in per_seed if p.get(key) is not None]
        std[key] = float(np.std(vals)) if len(vals) == len(per_seed) else None
        if vals:  # ratios (mRR, mCE) of a seed use that seed's own full-view mAP
            means[key] = float(np.mean(vals))
    return {"seeds": seeds, "std": std, **means}


# ------------------------------------------------------------------------------------------------ tables


def _pct(v: float | None, digits: int = 1) -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{100.0 * v:.{digits}f}"


def _md_table(header: Sequence[str], body: Sequence[Sequence[str]], left: int = 1) -> str:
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
    agg = _aggregate(rows)
    models = _models(rows)
    conds = _condition_order(r["condition"] for r in rows)

    def cell(model: str, cond: str) -> str:
        v = agg.get((model, cond))
        if v is None:
            return "-"
        return _pct(v["mAP"]) + (f" ± {_pct(v['std'])} ({v['n']})" if v["n"] > 1 else "")

    pivot = _md_table(["condition", *models], [[c, *(cell(m, c) for m in models)] for c in conds])
    classes = list(dict.fromkeys(c for r in rows for c in r["AP"]))
    body = []
    for m in models:
        for c in conds:
            if (m, c) in agg:
                v = agg[(m, c)]
                body.append([m, c, _pct(v["mAP"]), *(_pct(v["AP"].get(k)) for k in classes)])
    per_class = _md_table(["model", "condition", "mAP", *classes], body, left=2)
    source = provenance(rows)
    source = f"{source}\n\n" if source else ""
    return f"### mAP (%)\n\n{source}{pivot}\n\n### AP per class (%)\n\n{per_class}\n"


def provenance(rows: Sequence[Mapping[str, Any]]) -> str:
    """One line naming, per model, the split its rows were scored on and the checkpoint (``last``/``best``, step).

    Empty when the rows carry none of ``split`` / ``checkpoint`` / ``step`` (reports written before they did).
    """
    per_model: dict[str, list[str]] = {}
    for r in rows:
        if not any(k in r for k in ("split", "checkpoint", "step")):
            continue
        parts = [f"split `{r.get('split', '?')}`", f"checkpoint `{r.get('checkpoint', '?')}`"]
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
    header = ["model", "full", "missing mean", "missing mRR", "persistent mean", "random mean", "corr. mRR", "corr. mCE"]
    seeded = any(s.get("seeds") for s in summary.values())

    def cell(s: Mapping[str, Any], key: str) -> str:
        std = (s.get("std") or {}).get(key)
        return _pct(s.get(key)) + (f" ± {_pct(std)}" if std is not None and s.get(key) is not None else "")

    body = [[m, *(cell(s, k) for k in _SPREAD_KEYS)] + ([str(len(s.get("seeds") or []) or 1)] if seeded else [])
            for m, s in summary.items()]
    return "### Robustness summary (%)\n\n" + _md_table(header + (["seeds"] if seeded else []), body) + "\n"


def rows_to_csv(rows: Sequence[Mapping[str, Any]]) -> str:
    """CSV: ``model, condition, mAP, AP_<class>..., <extra keys>`` (one line per row, fractions)."""
    rows = validate_rows(rows)
    classes = list(dict.fromkeys(c for r in rows for c in r["AP"]))
    extras = sorted({k for r in rows for k in r} - {"model", "condition", "mAP", "AP"})
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(["model", "condition", "mAP", *(f"AP_{c}" for c in classes), *extras])
    for r in rows:
        extra = [r.get(k, "") if isinstance(r.get(k, ""), str | int | float) else json.dumps(r[k]) for k in extras]
        writer.writerow([r["model"], r["condition"], r["mAP"], *(r["AP"].get(c, "") for c in classes), *extra])
    return buf.getvalue()


def format_metrics(result: Mapping[str, Any]) -> str:
    """Plain-text table of :func:`safemap_geo.eval.chamfer_ap.evaluate`'s result (APs in %)."""
    thr = list(result["thresholds"])
    header = ["class", "GT", "pred", *(f"AP@{t:g}" for t in thr), "AP"]
    body = []
    for name in result["class_names"]:
        aps = [result["AP_thr"][name][t] for t in thr]
        body.append([name, str(result["num_gts"][name]), str(result["num_preds"][name]),
                     *(_pct(a) for a in aps), _pct(result["AP"][name])])
    body.append(["mAP", "", "", *(_pct(result["mAP_thr"][t]) for t in thr), _pct(result["mAP"])])
    widths = [max(len(r[i]) for r in [header, *body]) for i in range(len(header))]
    fmt = lambda r: "  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths)))  # noqa: E731
    rule = "-" * len(fmt(header))
    return "\n".join([fmt(header), rule, *map(fmt, body[:-1]), rule, fmt(body[-1])])


# -------------------------------------------------------------------------------------------------- files


def write_json_atomic(path: str | Path, data: Any) -> Path:
    """Write strict JSON (NaN/inf -> null, numpy -> Python) through a temporary file and ``os.replace``."""
    return atomic_write_text(path, json.dumps(_jsonable(data), indent=2, allow_nan=False) + "\n")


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
        for name, fn in (("missing_views", plot_missing_views), ("random_k", plot_random_k),
                         ("corruptions", plot_corruptions)):
            p = fn(rows, out_dir / f"{stem}_{name}.png")
            if p is not None:
                paths[name] = p
    return paths


def load_report(path: str | Path) -> dict[str, Any]:
    """Read a ``report.json`` (or the ``report.json`` in a directory): ``{"results": rows, "summary": ...}``.

    Raises:
        ValueError: not JSON, no ``results`` list, or invalid rows (named by index).
    """
    path = Path(path)
    if path.is_dir():
        path = path / "report.json"
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(data, Mapping) or not isinstance(data.get("results"), list):
        raise ValueError(f"{path}: expected {{'results': [...], 'summary': {{...}}}}")
    try:
        rows = validate_rows(data["results"])
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
    return {**data, "results": rows, "summary": data.get("summary") or {}}


def gather_reports(sweep_dir: str | Path, name: str = "report.json") -> list[dict[str, Any]]:
    """Rows of every ``report.json`` under ``sweep_dir`` (recursively, sorted by path), each with ``"run"`` set
    to the report's directory relative to ``sweep_dir`` (POSIX, ``"."`` for ``sweep_dir`` itself).

    Write an aggregate of a sweep under another stem (or elsewhere), or a second gather will include it.
    """
    root = Path(sweep_dir)
    if not root.is_dir():
        raise ValueError(f"{root}: not a directory")
    rows = []
    for path in sorted(root.rglob(name)):
        run = path.parent.relative_to(root).as_posix()
        rows += [{**row, "run": run} for row in load_report(path)["results"]]
    return rows


# -------------------------------------------------------------------------------------------------- plots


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


def plot_missing_views(rows: Sequence[Mapping[str, Any]], path: str | Path) -> Path | None:
    """Bars of mAP (%) per missing view, one bar per model, each model's full-view mAP dashed."""
    rows = validate_rows(rows)
    agg = _aggregate(rows)
    models = [m for m in _models(rows) if _by_kind(agg, m)["missing"]]
    if not models:
        return None
    views = list(dict.fromkeys(parse_condition(c).arg for (_, c) in agg if parse_condition(c).kind == "missing"))
    fig = _figure(max(6.0, 1.1 * len(views) + 2), 4.0)
    ax = fig.add_subplot()
    width = 0.8 / len(models)
    for i, (model, colour) in enumerate(zip(models, _colours(len(models)))):
        k = _by_kind(agg, model)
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
    rows = validate_rows(rows)
    agg = _aggregate(rows)
    models = [m for m in _models(rows) if _by_kind(agg, m)["random"]]
    if not models:
        return None
    fig = _figure(6.0, 4.0)
    ax = fig.add_subplot()
    ticks: set[int] = set()
    for model, colour in zip(models, _colours(len(models))):
        k = _by_kind(agg, model)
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
    rows = validate_rows(rows)
    agg = _aggregate(rows)
    models = [m for m in _models(rows) if _by_kind(agg, m)["corruption"]]
    if not models:
        return None
    names = list(dict.fromkeys(parse_condition(c).arg for (_, c) in agg if parse_condition(c).kind == "corruption"))
    fig = _figure(2.6 * len(models) + 1.5, 0.45 * len(names) + 1.6)
    axes = fig.subplots(1, len(models), squeeze=False)[0]
    image = None
    for ax, model in zip(axes, models):
        corr = _by_kind(agg, model)["corruption"]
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
