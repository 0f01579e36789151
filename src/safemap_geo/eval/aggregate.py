"""Result rows: validation, aggregation over runs, per-model robustness summaries, loading and gathering.

A *row* is a dict ``{"model": str, "condition": str, "mAP": float, "AP": {class: float}}``; extra keys are
allowed and kept (e.g. ``"seed"``, ``"run"``). APs are fractions in [0, 1]. Conditions are the strings of
:mod:`~safemap_geo.eval.conditions`. Rows sharing (model, condition) (seeds, runs) are averaged.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .conditions import SEVERITIES, parse_condition
from .robustness import corruption_error, missing_view_summary, resilience_rate

__all__ = [
    "BASELINE",
    "SPREAD_KEYS",
    "aggregate_rows",
    "condition_order",
    "gather_reports",
    "load_report",
    "means_by_kind",
    "row_models",
    "summarize",
    "validate_rows",
]

BASELINE = "baseline"  # the model the corruption errors (mCE) are measured against
# the summary numbers that get a spread over training seeds (and the columns of the summary table)
SPREAD_KEYS = (
    "full",
    "missing_mean",
    "missing_mRR",
    "persistent_mean",
    "random_mean",
    "corruption_mRR",
    "corruption_mCE",
)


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
        ValueError: naming the row, for a missing model/condition/mAP, an unknown condition, or a
            non-fraction.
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


def aggregate_rows(rows: Sequence[Mapping[str, Any]]) -> dict[tuple[str, str], dict[str, Any]]:
    """(model, condition) -> {"mAP": mean, "std": std, "n": count, "AP": {class: mean}}, first-seen order
    (rows as :func:`validate_rows` returns them); ``std`` is the sample standard deviation over the cell's
    runs (0.0 for one run), as everywhere a spread over seeds is given."""
    groups: dict[tuple[str, str], list[Mapping[str, Any]]] = {}
    for row in rows:
        groups.setdefault((row["model"], row["condition"]), []).append(row)
    out = {}
    for key, group in groups.items():
        maps = np.array([r["mAP"] for r in group])
        classes = list(dict.fromkeys(c for r in group for c in r.get("AP", {})))
        ap = {c: float(np.mean([r["AP"][c] for r in group if c in r.get("AP", {})])) for c in classes}
        std = float(maps.std(ddof=1)) if maps.size > 1 else 0.0
        out[key] = {"mAP": float(maps.mean()), "std": std, "n": len(group), "AP": ap}
    return out


def row_models(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """The rows' model names, first-seen order."""
    return list(dict.fromkeys(r["model"] for r in rows))


def condition_order(conditions: Iterable[str]) -> list[str]:
    """full, missing:* (first-seen order), random:k (by k), corruption:* (first-seen name, severity order)."""
    conds = list(dict.fromkeys(conditions))
    parsed = {c: parse_condition(c) for c in conds}
    first_seen = {c: i for i, c in enumerate(conds)}
    names = list(dict.fromkeys(p.arg for p in parsed.values() if p.kind == "corruption"))
    kind_rank = {
        "full": 0,
        "missing": 1,
        "persistent": 1.5,
        "random": 2,
        "persistent-random": 2.5,
        "corruption": 3,
    }

    def key(c: str) -> tuple:
        p = parsed[c]
        if p.kind in ("random", "persistent-random"):
            return (kind_rank[p.kind], p.arg, 0)
        if p.kind == "corruption":
            return (3, names.index(p.arg), SEVERITIES.index(p.severity))
        return (kind_rank[p.kind], first_seen[c], 0)

    return sorted(conds, key=key)


def means_by_kind(agg: Mapping[tuple[str, str], Mapping[str, Any]], model: str) -> dict[str, Any]:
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
        training seed), each seed is summarised alone, its numbers are means over the seeds that have them,
        and ``"seeds"`` / ``"std"`` (the sample standard deviation of each number over the seeds) are added.
    """
    rows = validate_rows(rows)
    agg = aggregate_rows(rows)
    kinds = {m: means_by_kind(agg, m) for m in row_models(rows)}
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
                common = [
                    sev for sev in SEVERITIES if sev in levels and sev in base["corruption"].get(name, {})
                ]
                if common:
                    ces.append(
                        corruption_error(
                            [levels[v] for v in common], [base["corruption"][name][v] for v in common]
                        )
                    )
            s["corruption_mCE"] = float(np.mean(ces)) if ces else None
        s.update(_seed_spread([r for r in rows if r["model"] == model], base_rows))
        out[model] = s
    return out


def _seed_spread(
    model_rows: Sequence[Mapping[str, Any]], base_rows: Sequence[Mapping[str, Any]]
) -> dict[str, Any]:
    """``{"seeds": [...], "std": {key: std over seeds}}`` when the rows carry two or more ``seed`` values.

    Each seed's rows are summarised on their own (the CE reference rows shared); every summary number becomes
    the mean over the seeds that have it (so a corruption mRR measured on one seed uses that seed's full-view
    mAP) and ``std`` its sample standard deviation over the seeds (None unless every seed has it).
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
    for key in SPREAD_KEYS:
        vals = [p[key] for p in per_seed if p.get(key) is not None]
        std[key] = float(np.std(vals, ddof=1)) if len(vals) == len(per_seed) else None
        if vals:  # ratios (mRR, mCE) of a seed use that seed's own full-view mAP
            means[key] = float(np.mean(vals))
    return {"seeds": seeds, "std": std, **means}


# -------------------------------------------------------------------------------------------------- files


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
    """Rows of every ``report.json`` under ``sweep_dir`` (recursively, sorted by path), each with ``"run"``
    set to the report's directory relative to ``sweep_dir`` (POSIX, ``"."`` for ``sweep_dir`` itself).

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
