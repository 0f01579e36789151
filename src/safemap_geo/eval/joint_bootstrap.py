"""The difference of two arms over training seeds, with an interval that holds both of its errors.

A study trains each arm with several seeds and scores every run on the same test scenes. The seed-mean
difference ``D = mean_i(d_i)`` (``d_i``: seed i's mean-over-conditions mAP of arm a minus arm b, in points)
then carries two errors:

- **the seed spread**: another set of training seeds gives other ``d_i``. Its part of the variance of ``D``
  is ``s_seed^2 / n``, with ``s_seed`` the sample standard deviation of the n per-seed differences.
- **the scene error**: another set of test scenes gives another ``D``. The scenes are shared by every seed
  and both arms, so their error does not average out over seeds. Its variance ``var_scene`` is estimated by
  a *joint* scene bootstrap: each replicate draws the scenes once, with replacement, and applies that one
  draw to every seed of both arms (:func:`~safemap_geo.eval.bootstrap.paired_replicates`). Drawing each
  seed's scenes on its own would treat the shared scene error as independent and shrink it by about 1/n.

The interval is ``D ± t_{n-1, (1 + level) / 2} * sqrt(s_seed^2 / n + var_scene)``. The two variances are
added as independent parts. ``s_seed`` is measured on the scenes scored, so it also holds the part of the
scene error that differs between seeds, which ``var_scene`` counts once more: the sum errs on the wide side.
The t quantile with n - 1 degrees of freedom covers the few seeds; it also multiplies the scene part, which
is wider than a normal quantile would be. For one seed, the seed spread is unknown. The interval is then the
percentile interval of the replicates, the paired scene bootstrap of that seed.

Conventions: differences in mAP points; deterministic given ``seed``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from scipy import stats

from safemap_geo.eval.bootstrap import num_scenes, paired_replicates

__all__ = ["joint_interval", "joint_scene_bootstrap"]


def joint_interval(per_seed: Sequence[float], replicates: np.ndarray, level: float = 0.95) -> dict[str, Any]:
    """The seed-mean difference and its interval from per-seed differences and the joint replicates.

    Args:
        per_seed: (n,) each seed's difference on the scenes scored (points).
        replicates: (B,) the seed-mean difference on each joint scene replicate (points), B >= 2.
        level: central coverage, in (0, 1).

    Returns:
        ``{diff, seed_std, scene_std, std, t, lo, hi, level, seeds, method}``: ``diff`` the mean of
        ``per_seed``; ``seed_std`` their sample std (None for one seed); ``scene_std`` sqrt(var_scene);
        ``std`` the combined standard error; ``t`` the quantile used (None for one seed); ``method``
        ``"t"`` or ``"percentile"`` (one seed).

    Raises:
        ValueError: no seed, fewer than 2 replicates, a non-finite value, ``level`` outside (0, 1).
    """
    d = np.asarray(per_seed, dtype=np.float64).reshape(-1)
    reps = np.asarray(replicates, dtype=np.float64).reshape(-1)
    if d.size < 1 or reps.size < 2:
        raise ValueError(f"joint_interval: need >= 1 seed and >= 2 replicates, got {d.size}, {reps.size}")
    if not 0.0 < level < 1.0:
        raise ValueError(f"joint_interval: level must be in (0, 1), got {level}")
    if not (np.all(np.isfinite(d)) and np.all(np.isfinite(reps))):
        raise ValueError("joint_interval: the differences hold NaN or inf")
    n, diff = int(d.size), float(d.mean())
    scene_var = float(np.var(reps, ddof=1))
    out = {"diff": diff, "scene_std": math.sqrt(scene_var), "level": float(level), "seeds": n}
    if n == 1:
        tail = 100 * (1 - level) / 2
        lo, hi = np.percentile(reps, [tail, 100 - tail])
        std = math.sqrt(scene_var)
        return {
            **out,
            "seed_std": None,
            "std": std,
            "t": None,
            "lo": float(lo),
            "hi": float(hi),
            "method": "percentile",
        }
    seed_std = float(np.std(d, ddof=1))
    std = math.sqrt(seed_std**2 / n + scene_var)
    t = float(stats.t.ppf(0.5 + level / 2, n - 1))
    return {
        **out,
        "seed_std": seed_std,
        "std": std,
        "t": t,
        "lo": diff - t * std,
        "hi": diff + t * std,
        "method": "t",
    }


Runs = Sequence[Sequence[Mapping[str, Any]]]  # per seed, a match record per condition


def joint_scene_bootstrap(
    a: Runs, b: Runs, replicates: int = 1000, level: float = 0.95, *, seed: int = 0, groups: Any = None,
    memo: dict | None = None,
) -> dict[str, Any]:  # fmt: skip
    """Arm a minus arm b over seeds, with the interval of :func:`joint_interval`, in points.

    Args:
        a, b: one entry per seed (the same draws, in the same order), each a list of match records, one per
            condition; every record scored on the same scenes.
        replicates: joint scene draws (B >= 2).
        level: central coverage.
        seed: seed of the draws.
        groups: (S,) the scene of each sample, drawn together; None: every sample is its own scene.
        memo: see :func:`~safemap_geo.eval.bootstrap.paired_scene_bootstrap`.

    Returns:
        :func:`joint_interval`'s dict plus ``per_seed`` (the n differences), ``replicates``, ``num_samples``
        and ``num_scenes``.

    Raises:
        ValueError: as :func:`~safemap_geo.eval.bootstrap.paired_replicates` and :func:`joint_interval`.
    """
    if int(replicates) < 2:
        raise ValueError(f"joint_scene_bootstrap: need >= 2 replicates, got {replicates}")
    per_pair = paired_replicates(a, b, replicates, seed, groups, memo)  # (n, 1 + B)
    out = joint_interval(per_pair[:, 0], per_pair[:, 1:].mean(axis=0), level)
    s = int(np.asarray(a[0][0]["gt_counts"]).shape[0])
    return {
        **out,
        "per_seed": [float(x) for x in per_pair[:, 0]],
        "replicates": int(replicates),
        "num_samples": s,
        "num_scenes": num_scenes(s, groups),
    }
