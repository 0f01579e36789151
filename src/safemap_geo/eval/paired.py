"""Seed-paired comparisons of two models' report rows, and the AP by wedge group over seeds.

A study trains every arm with the same seeds from the same reference checkpoint, so two arms are compared
seed by seed: for each seed both arms have, the mean mAP over a set of conditions (e.g. every
``missing:<CAM>``, the mean one-missing mAP), and their difference; the comparison is the mean ± sample
standard deviation of those differences. Only seeds both arms have count; the others are listed.

Conditions are given as a kind of :mod:`~safemap_geo.eval.conditions` (``"missing"``, ``"persistent"``,
``"random"``, ...: every condition of that kind the first arm has) or as a list of condition names
(``["persistent:CAM_FRONT"]``).

Rows are :mod:`~safemap_geo.eval.aggregate` rows (``model``, ``condition``, ``mAP`` as a fraction, ``seed``);
wedge documents are the ``wedge_<model>-s<seed>.json`` files of ``eval.wedge_split=true``.
"""

from __future__ import annotations

import statistics
from collections.abc import Mapping, Sequence
from typing import Any

from safemap_geo.eval.conditions import KINDS, parse_condition
from safemap_geo.eval.tables import md_table

__all__ = [
    "comparisons_to_markdown",
    "paired_difference",
    "seed_means",
    "wedge_summary",
    "wedge_to_markdown",
]


def _kind(condition: str) -> str:
    return parse_condition(condition).kind


def _conditions(rows: Sequence[Mapping[str, Any]], model: str, conditions: str | Sequence[str]) -> list[str]:
    if isinstance(conditions, str):
        if conditions not in KINDS:
            raise ValueError(
                f"conditions must be one of {list(KINDS)} or a list of names, got {conditions!r}"
            )
        names = {r["condition"] for r in rows if r["model"] == model}
        return sorted(c for c in names if _kind(c) == conditions)
    return [str(c) for c in conditions]


def seed_means(rows: Sequence[Mapping[str, Any]], model: str, conditions: Sequence[str]) -> dict[int, float]:
    """Seed -> mean mAP (fraction) of ``model`` over ``conditions``, for the seeds that have every one of
    them (a seed with a condition missing, e.g. an evaluation still to run, is left out)."""
    by_seed: dict[int, dict[str, float]] = {}
    for r in rows:
        if r["model"] == model and r["condition"] in conditions and r.get("seed") is not None:
            by_seed.setdefault(int(r["seed"]), {})[r["condition"]] = float(r["mAP"])
    return {s: sum(v.values()) / len(v) for s, v in sorted(by_seed.items()) if len(v) == len(set(conditions))}


def _spread(values: Sequence[float]) -> tuple[float | None, float | None]:
    if not values:
        return None, None
    return statistics.fmean(values), statistics.stdev(values) if len(values) > 1 else None


def paired_difference(
    rows: Sequence[Mapping[str, Any]],
    a: str,
    b: str,
    conditions: str | Sequence[str] = "missing",
    target: float | None = None,
) -> dict[str, Any]:
    """Model ``a`` minus model ``b``, paired by seed, in mAP points (percent).

    Returns ``{a, b, conditions, seeds, a_values, b_values, diffs, mean, std, a_mean, b_mean, unpaired,
    target, met}``: the per-seed values (points) for the seeds both have, the mean and sample standard
    deviation of the differences (``std`` None for one seed; ``mean`` None for none), the seeds only one
    model has, and, with a ``target`` (points), whether the mean difference reaches it.
    """
    names = _conditions(rows, a, conditions)
    if not names:
        raise ValueError(f"paired_difference: model {a!r} has no {conditions!r} condition in the rows")
    ma, mb = seed_means(rows, a, names), seed_means(rows, b, names)
    seeds = sorted(set(ma) & set(mb))
    av, bv = [100 * ma[s] for s in seeds], [100 * mb[s] for s in seeds]
    diffs = [x - y for x, y in zip(av, bv)]
    mean, std = _spread(diffs)
    return {
        "a": a,
        "b": b,
        "conditions": conditions if isinstance(conditions, str) else list(names),
        "seeds": seeds,
        "a_values": av,
        "b_values": bv,
        "diffs": diffs,
        "mean": mean,
        "std": std,
        "a_mean": _spread(av)[0],
        "b_mean": _spread(bv)[0],
        "unpaired": sorted(set(ma) ^ set(mb)),
        "target": target,
        "met": None if target is None or mean is None else mean >= target,
    }


def wedge_summary(docs: Sequence[Mapping[str, Any]], kind: str = "missing") -> list[dict[str, Any]]:
    """Per (model, group): the mean over seeds of each seed's group mAP over its ``kind:<CAM>`` conditions, in
    points, with the sample std over seeds and the mean number of GT instances per condition.

    A seed's value weights each condition by its GT instances in the group, so a camera whose wedge holds one
    instance (an AP of 0 or 100) moves it by its share only; groups without GT in a condition are skipped."""
    per: dict[tuple[str, str], list[tuple[float, float]]] = {}
    for doc in docs:
        groups: dict[str, list[tuple[float, int]]] = {}
        for r in doc.get("rows", []):
            if _kind(r["condition"]) == kind and r.get("mAP") is not None:
                groups.setdefault(r["group"], []).append((float(r["mAP"]), int(r["num_gt"])))
        for group, vals in groups.items():
            m = 100 * sum(v * n for v, n in vals) / sum(n for _, n in vals)
            per.setdefault((str(doc["model"]), group), []).append((m, statistics.fmean(n for _, n in vals)))
    out = []
    for (model, group), vals in per.items():
        mean, std = _spread([v for v, _ in vals])
        out.append(
            {
                "model": model,
                "group": group,
                "mean": mean,
                "std": std,
                "seeds": len(vals),
                "num_gt": statistics.fmean(n for _, n in vals),
            }
        )
    return out


def _pm(mean: float | None, std: float | None) -> str:
    if mean is None:
        return "-"
    return f"{mean:+.1f}" + (f" ± {std:.1f}" if std is not None else "")


def comparisons_to_markdown(comparisons: Sequence[Mapping[str, Any]]) -> str:
    """Markdown table, one row per :func:`paired_difference` (points).

    A comparison with a ``scene`` entry (:func:`~safemap_geo.eval.bootstrap.paired_scene_bootstrap`) also
    shows the scene-bootstrap interval of its difference; the column appears once any comparison has one."""
    scenes = any(c.get("scene") for c in comparisons)
    body = []
    for c in comparisons:
        cond = c["conditions"] if isinstance(c["conditions"], str) else ", ".join(c["conditions"])
        per_seed = ", ".join(f"s{s}: {d:+.1f}" for s, d in zip(c["seeds"], c["diffs"])) or "-"
        met = "" if c["met"] is None else f" (target {c['target']:+.1f}: {'met' if c['met'] else 'missed'})"
        line = [
            f"{c['a']} − {c['b']}",
            cond,
            "-" if c["a_mean"] is None else f"{c['a_mean']:.1f}",
            "-" if c["b_mean"] is None else f"{c['b_mean']:.1f}",
            _pm(c["mean"], c["std"]) + met,
        ]
        if scenes:
            sc = c.get("scene")
            line.append("-" if not sc else f"[{sc['lo']:+.1f}, {sc['hi']:+.1f}]")
        body.append([*line, per_seed, str(len(c["seeds"]))])
    head = ["comparison", "conditions", "a", "b", "a − b"]
    head += ["scenes, 95 %"] if scenes else []
    return md_table([*head, "per seed", "seeds"], body, left=2) + "\n"


def wedge_to_markdown(wedge: Sequence[Mapping[str, Any]]) -> str:
    """Markdown table of :func:`wedge_summary`: a row per model, a column per group (mean ± std over seeds,
    then the mean GT instances per condition, ``n``, so a group of a few instances reads as such)."""
    groups = sorted({w["group"] for w in wedge})
    cell = {(w["model"], w["group"]): w for w in wedge}
    rows = []
    for m in dict.fromkeys(w["model"] for w in wedge):
        line = [m]
        for g in groups:
            w = cell.get((m, g))
            std = "" if w is None or w["std"] is None else f" ± {w['std']:.1f}"
            line.append("-" if w is None else f"{w['mean']:.1f}{std} (n {w['num_gt']:.0f})")
        line.append(str(max(cell[(m, g)]["seeds"] for g in groups if (m, g) in cell)))
        rows.append(line)
    return md_table(["model", *groups, "seeds"], rows) + "\n"
