"""Robustness metrics: MapBench / RoboBEV resilience rate (RR) and corruption error (CE), missing-view
summaries.

Definitions (MapBench, NeurIPS 2024 D&B; RoboBEV), for corruption i at severity levels l = 1..L (L = 3:
easy, moderate, hard), accuracy A_il (mAP) and the clean accuracy A_clean:

- ``RR_i = sum_l A_il / (L * A_clean)``; ``mRR = mean_i RR_i``;
- ``CE_i = sum_l (1 - A_il) / sum_l (1 - A^base_il)``; ``mCE = mean_i CE_i`` (the baseline model scores 100%).

With one value per corruption (e.g. the mean over levels m_i), ``RR_i = m_i / A_clean``.

Missing views: per-view mAP with view v missing, their mean, and ``mRR = mean_v mAP_v / mAP_full``.

Conventions: accuracies are fractions in [0, 1] (CE needs them; RR does not care) and so are the returned
rates (0.491 = 49.1 %). Each corruption maps to a sequence of per-level accuracies or to a single number (one
level).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

__all__ = [
    "corruption_error",
    "mean_corruption_error",
    "mean_resilience_rate",
    "missing_view_summary",
    "resilience_rate",
    "robustness_summary",
]

Levels = Sequence[float] | float


def _levels(values: Levels, what: str) -> np.ndarray:
    arr = np.atleast_1d(np.asarray(values, dtype=np.float64))
    if arr.ndim != 1 or arr.size == 0:
        raise ValueError(f"{what}: expected a number or a non-empty sequence of per-level accuracies")
    if not np.isfinite(arr).all():
        raise ValueError(f"{what}: accuracies must be finite, got {arr.tolist()}")
    if (arr < 0).any() or (arr > 1).any():
        raise ValueError(
            f"{what}: accuracies must be fractions in [0, 1] (not percentages), got {arr.tolist()}"
        )
    return arr


def resilience_rate(corrupted: Levels, clean: float) -> float:
    """``RR = sum_l A_l / (L * A_clean)``.

    Args:
        corrupted: per-level accuracies (L,) or one number.
        clean: clean accuracy, > 0.

    Returns:
        RR as a fraction (1.0 = no loss).
    """
    a = _levels(corrupted, "corrupted")
    c = float(_levels(clean, "clean")[0])
    if c <= 0:
        raise ValueError(f"clean accuracy must be > 0 for a resilience rate, got {clean}")
    return float(a.sum() / (a.size * c))


def corruption_error(corrupted: Levels, baseline: Levels) -> float:
    """``CE = sum_l (1 - A_l) / sum_l (1 - A^base_l)``.

    Args:
        corrupted: per-level accuracies (L,) of the model (or one number).
        baseline: the baseline model's per-level accuracies, same L.

    Returns:
        CE as a fraction (1.0 = as bad as the baseline; lower is better).
    """
    a, b = _levels(corrupted, "corrupted"), _levels(baseline, "baseline")
    if a.shape != b.shape:
        raise ValueError(f"model has {a.size} severity levels but the baseline has {b.size}")
    denom = float((1.0 - b).sum())
    if denom <= 0:
        raise ValueError("the baseline's accuracy is 1 at every level: corruption error undefined")
    return float((1.0 - a).sum() / denom)


def mean_resilience_rate(corrupted: Mapping[str, Levels], clean: float) -> float:
    """``mRR = mean_i RR_i`` over the corruptions of ``corrupted`` ({name: per-level accuracies})."""
    if not corrupted:
        raise ValueError("no corruptions given")
    return float(np.mean([resilience_rate(v, clean) for v in corrupted.values()]))


def mean_corruption_error(corrupted: Mapping[str, Levels], baseline: Mapping[str, Levels]) -> float:
    """``mCE = mean_i CE_i``; ``baseline`` needs every corruption of ``corrupted``."""
    if not corrupted:
        raise ValueError("no corruptions given")
    missing = [k for k in corrupted if k not in baseline]
    if missing:
        raise ValueError(f"baseline lacks corruption(s) {missing}")
    return float(np.mean([corruption_error(v, baseline[k]) for k, v in corrupted.items()]))


def robustness_summary(
    corrupted: Mapping[str, Levels], clean: float, baseline: Mapping[str, Levels] | None = None
) -> dict[str, Any]:
    """Per-corruption RR (and CE when a baseline is given) and their means.

    Returns:
        ``{"RR": {name: rr}, "mRR": float, "CE": {name: ce} | None, "mCE": float | None}``.
    """
    rr = {k: resilience_rate(v, clean) for k, v in corrupted.items()}
    out: dict[str, Any] = {"RR": rr, "mRR": float(np.mean(list(rr.values()))) if rr else math.nan}
    out["CE"] = out["mCE"] = None
    if baseline is not None:
        ce = {k: corruption_error(v, baseline[k]) for k, v in corrupted.items() if k in baseline}
        if len(ce) != len(rr):
            raise ValueError(f"baseline lacks corruption(s) {[k for k in corrupted if k not in baseline]}")
        out["CE"], out["mCE"] = ce, float(np.mean(list(ce.values()))) if ce else math.nan
    return out


def missing_view_summary(per_view: Mapping[str, float], full: float | None = None) -> dict[str, Any]:
    """Missing-view table: per view, mean over views, resilience over views.

    Args:
        per_view: {camera name: mAP with that view missing}.
        full: mAP with every view (None: no rates).

    Returns:
        ``{"per_view": {view: mAP}, "mean": float, "worst": view, "best": view, "RR": {view: mAP_v / full} |
        None, "mRR": float | None}``.
    """
    if not per_view:
        raise ValueError("no views given")
    values = {k: float(_levels(v, f"view {k}")[0]) for k, v in per_view.items()}
    out: dict[str, Any] = {
        "per_view": values,
        "mean": float(np.mean(list(values.values()))),
        "worst": min(values, key=values.get),
        "best": max(values, key=values.get),
        "RR": None,
        "mRR": None,
    }
    if full is not None:
        rr = {k: resilience_rate(v, full) for k, v in values.items()}
        out["RR"], out["mRR"] = rr, float(np.mean(list(rr.values())))
    return out
