"""Draw-paired comparisons of two models' report rows, and the AP by wedge group over seeds.

A study trains every arm with the same seeds from the same reference checkpoint, so two arms are compared
draw by draw: a draw is a (reference, training seed) pair, and for each draw both arms have, the mean mAP
over a set of conditions (e.g. every ``missing:<CAM>``, the mean one-missing mAP), and their difference; the
comparison is the mean ± sample standard deviation of those differences. Only draws both arms have count;
the others are listed.

A row names its draw by ``seed`` (the training seed) and ``reference`` (a digest of the ``model.init_from``
the fine-tune started from, written by ``safemap-eval``); rows without ``reference`` (older reports) belong to
the draw ``(None, seed)``. Two runs of one seed from different references are different draws and are never
paired with each other's arms. One model with two rows for one draw and condition (two runs of one draw, or
one run scored twice) is refused with a ValueError: which one counts is not for the comparison to guess.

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
    "GROUP_RENAMES",
    "cmap_summary",
    "cmap_to_markdown",
    "comparisons_to_markdown",
    "draw_key",
    "draw_label",
    "draw_means",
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


#: wedge group names of saved ``wedge_*.json`` files written before the groups were named for their rule
GROUP_RENAMES = {"inside-covered": "mostly-covered", "inside-unseen": "mostly-unseen"}

Draw = tuple[str | None, int]


def draw_key(row: Mapping[str, Any]) -> Draw | None:
    """``(reference, seed)`` of a report row: the draw it belongs to; None for a row without a seed."""
    if row.get("seed") is None:
        return None
    ref = row.get("reference")
    return (None if ref is None else str(ref), int(row["seed"]))


def draw_label(key: Draw) -> str:
    """``s<seed>`` or ``s<seed>@<reference>`` (the reference digest's first 6 characters)."""
    ref, seed = key
    return f"s{seed}" + ("" if ref is None else f"@{ref[:6]}")


def draw_means(rows: Sequence[Mapping[str, Any]], model: str, conditions: Sequence[str]) -> dict[Draw, float]:
    """Draw ``(reference, seed)`` -> mean mAP (fraction) of ``model`` over ``conditions``, for the draws that
    have every one of them (a draw with a condition missing, e.g. an evaluation still to run, is left out).

    Raises:
        ValueError: ``model`` has two rows for one draw and condition (the message names model, seed,
            reference and condition).
    """
    by_draw: dict[Draw, dict[str, float]] = {}
    for r in rows:
        key = draw_key(r)
        if r["model"] != model or r["condition"] not in conditions or key is None:
            continue
        seen = by_draw.setdefault(key, {})
        if r["condition"] in seen:
            raise ValueError(
                f"model {model!r} has two rows for seed {key[1]} (reference {key[0]}) under condition "
                f"{r['condition']!r}: two runs of one draw, or one run scored twice; keep one"
            )
        seen[r["condition"]] = float(r["mAP"])
    want = len(set(conditions))
    keys = sorted(by_draw, key=_order)
    return {k: sum(by_draw[k].values()) / want for k in keys if len(by_draw[k]) == want}


def _order(key: Draw) -> tuple[int, str]:
    return key[1], "" if key[0] is None else key[0]


def seed_means(rows: Sequence[Mapping[str, Any]], model: str, conditions: Sequence[str]) -> dict[int, float]:
    """Seed -> mean mAP (fraction) of ``model`` over ``conditions`` (:func:`draw_means` of a model whose rows
    come from one reference).

    Raises:
        ValueError: duplicates (see :func:`draw_means`), or two references with one seed.
    """
    out: dict[int, float] = {}
    for (_, seed), value in draw_means(rows, model, conditions).items():
        if seed in out:
            raise ValueError(f"model {model!r} has seed {seed} from two references; pair by draw_means")
        out[seed] = value
    return out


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
    """Model ``a`` minus model ``b``, paired by draw (reference and seed), in mAP points (percent).

    Returns ``{a, b, conditions, draws, seeds, a_values, b_values, diffs, mean, std, a_mean, b_mean,
    unpaired, target, met}``: the per-draw values (points) for the draws both have (``draws``: their
    ``(reference, seed)``, ``seeds`` their seeds), the mean and sample standard deviation of the differences
    (``std`` None for one draw; ``mean`` None for none), the draws only one model has, and, with a ``target``
    (points), whether the mean difference reaches it.

    Raises:
        ValueError: no such condition for ``a``, or an arm with two rows for one draw and condition.
    """
    names = _conditions(rows, a, conditions)
    if not names:
        raise ValueError(f"paired_difference: model {a!r} has no {conditions!r} condition in the rows")
    ma, mb = draw_means(rows, a, names), draw_means(rows, b, names)
    draws = [k for k in ma if k in mb]
    av, bv = [100 * ma[k] for k in draws], [100 * mb[k] for k in draws]
    diffs = [x - y for x, y in zip(av, bv)]
    mean, std = _spread(diffs)
    return {
        "a": a,
        "b": b,
        "conditions": conditions if isinstance(conditions, str) else list(names),
        "draws": draws,
        "seeds": [seed for _, seed in draws],
        "a_values": av,
        "b_values": bv,
        "diffs": diffs,
        "mean": mean,
        "std": std,
        "a_mean": _spread(av)[0],
        "b_mean": _spread(bv)[0],
        "unpaired": [draw_label(k) for k in sorted(set(ma) ^ set(mb), key=_order)],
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
                group = GROUP_RENAMES.get(r["group"], r["group"])
                groups.setdefault(group, []).append((float(r["mAP"]), int(r["num_gt"])))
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


def _interval(sc: Mapping[str, Any] | None) -> str:
    if not sc:
        return "-"
    side = "above 0" if sc["lo"] > 0 else "below 0" if sc["hi"] < 0 else "holds 0"
    return f"[{sc['lo']:+.1f}, {sc['hi']:+.1f}] ({side})"


def comparisons_to_markdown(comparisons: Sequence[Mapping[str, Any]]) -> str:
    """Markdown table, one row per :func:`paired_difference` (points).

    A comparison with a ``label`` names what it reads before the arms. A comparison with a ``scene`` entry
    (:func:`~safemap_geo.eval.joint_bootstrap.joint_scene_bootstrap`) also shows its joint interval over
    seeds and scenes, and whether it lies above or below 0; the column appears once any comparison has one."""
    scenes = any(c.get("scene") for c in comparisons)
    body = []
    for c in comparisons:
        cond = c["conditions"] if isinstance(c["conditions"], str) else ", ".join(c["conditions"])
        keys = c.get("draws") or [(None, s) for s in c["seeds"]]
        per_seed = ", ".join(f"{draw_label(k)}: {d:+.1f}" for k, d in zip(keys, c["diffs"])) or "-"
        met = "" if c["met"] is None else f" (target {c['target']:+.1f}: {'met' if c['met'] else 'missed'})"
        name = f"{c['a']} − {c['b']}"
        line = [
            f"{c['label']}: {name}" if c.get("label") else name,
            cond,
            "-" if c["a_mean"] is None else f"{c['a_mean']:.1f}",
            "-" if c["b_mean"] is None else f"{c['b_mean']:.1f}",
            _pm(c["mean"], c["std"]) + met,
        ]
        if scenes:
            line.append(_interval(c.get("scene")))
        body.append([*line, per_seed, str(len(c["seeds"]))])
    head = ["comparison", "conditions", "a", "b", "a − b"]
    head += ["seeds and scenes, 95 %"] if scenes else []
    return md_table([*head, "per seed", "seeds"], body, left=2) + "\n"


def cmap_summary(rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Per model, MapTracker's C-mAP of its full-view rows (``metrics.cmap``, scored with
    ``eval.also=[cmap]``) over draws: mean and sample std (points), the mean mAP of the same predictions
    (those above C-mAP's score cut), and the number of draws.

    Raises:
        ValueError: a model with two full rows for one draw (see :func:`draw_means`).
    """
    by_model: dict[str, dict[Draw, tuple[float, float]]] = {}
    for r in rows:
        cm, key = (r.get("metrics") or {}).get("cmap"), draw_key(r)
        if cm is None or r["condition"] != "full" or key is None:
            continue
        seen = by_model.setdefault(r["model"], {})
        if key in seen:
            raise ValueError(f"model {r['model']!r} has two full rows with C-mAP for draw {draw_label(key)}")
        seen[key] = (100.0 * float(cm["mAP"]), 100.0 * float(cm["mAP_same_predictions"]))
    out = []
    for model, draws in by_model.items():
        mean, std = _spread([c for c, _ in draws.values()])
        same = statistics.fmean(m for _, m in draws.values())
        out.append({"model": model, "mean": mean, "std": std, "same_predictions": same, "draws": len(draws)})
    return out


def cmap_to_markdown(summary: Sequence[Mapping[str, Any]]) -> str:
    """Markdown table of :func:`cmap_summary`."""
    rows = [
        [
            c["model"],
            f"{c['mean']:.1f}" + ("" if c["std"] is None else f" ± {c['std']:.1f}"),
            f"{c['same_predictions']:.1f}",
            str(c["draws"]),
        ]
        for c in summary
    ]
    return md_table(["model", "C-mAP, full", "mAP of the same predictions", "seeds"], rows) + "\n"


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
