"""Joint scene bootstrap over seeds: one draw of the scenes for every seed and both arms."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats
from vector_scenes import random_scene

from safemap_geo.eval.bootstrap import paired_scene_bootstrap
from safemap_geo.eval.chamfer_ap import evaluate
from safemap_geo.eval.joint_bootstrap import joint_interval, joint_scene_bootstrap

NUM = 40


@pytest.fixture(scope="module")
def records():
    """Four models' match records on the same 40 scenes (same GT, differently noisy predictions)."""
    preds, gts = random_scene(11, num_samples=NUM)
    out = []
    for k in range(4):
        rng = np.random.default_rng(k)
        noisy = [
            {
                "pts": [p + rng.normal(0, 0.3 * k, size=p.shape) for p in s["pts"]],
                "labels": s["labels"],
                "scores": list(rng.permutation(len(s["scores"])) + rng.uniform(0, 0.5, len(s["scores"]))),
            }
            for s in preds
        ]
        out.append(evaluate(noisy, gts, return_matches=True)["matches"])
    return out


def test_one_draw_of_the_scenes_serves_every_seed(records):
    r1, r2 = records[0], records[2]
    # seed 1's difference is seed 0's negated: under one shared draw they cancel on every replicate
    opposite = joint_scene_bootstrap([[r1], [r2]], [[r2], [r1]], replicates=300, seed=3)
    assert opposite["diff"] == pytest.approx(0.0, abs=1e-12)
    assert opposite["scene_std"] == pytest.approx(0.0, abs=1e-9)
    # two identical seeds: the shared draw keeps the one-seed scene error, where seeds resampled each on
    # their own would average half of it away
    same = joint_scene_bootstrap([[r1], [r1]], [[r2], [r2]], replicates=300, seed=3)
    one = paired_scene_bootstrap([[r1]], [[r2]], replicates=300, seed=3)
    assert same["scene_std"] == pytest.approx(one["std"], rel=1e-9) and one["std"] > 0.5
    each = [paired_scene_bootstrap([[r1]], [[r2]], replicates=300, seed=s)["std"] for s in (3, 4)]
    independent = math.sqrt(each[0] ** 2 + each[1] ** 2) / 2  # the std of the mean of two independent draws
    assert independent < 0.8 * same["scene_std"]


def test_interval_holds_the_seed_spread_and_the_scene_error(records):
    r = records
    out = joint_scene_bootstrap([[r[0]], [r[1]], [r[3]]], [[r[2]]] * 3, replicates=200, seed=1)
    d = np.asarray(out["per_seed"])
    assert out["diff"] == pytest.approx(d.mean()) and out["seeds"] == 3 and out["method"] == "t"
    assert out["seed_std"] == pytest.approx(np.std(d, ddof=1))
    t = stats.t.ppf(0.975, 2)
    half = t * math.sqrt(out["seed_std"] ** 2 / 3 + out["scene_std"] ** 2)
    assert out["lo"] == pytest.approx(out["diff"] - half) and out["hi"] == pytest.approx(out["diff"] + half)
    assert joint_scene_bootstrap([[r[0]], [r[1]], [r[3]]], [[r[2]]] * 3, replicates=200, seed=1) == out


def test_interval_widens_with_the_seed_spread():
    reps = np.random.default_rng(0).normal(0, 0.3, 500)
    narrow = joint_interval([1.0, 1.1, 0.9], reps)
    wide = joint_interval([0.0, 2.0, 1.0], reps)
    assert narrow["diff"] == pytest.approx(wide["diff"])
    assert wide["hi"] - wide["lo"] > narrow["hi"] - narrow["lo"] > 0
    none = joint_interval([1.0, 1.0, 1.0], reps)  # no seed spread: the scene error alone, times t(2)
    assert none["hi"] - none["diff"] == pytest.approx(stats.t.ppf(0.975, 2) * np.std(reps, ddof=1))


def test_one_seed_is_the_paired_scene_bootstrap(records):
    a, b = [[records[0], records[1]]], [[records[2], records[3]]]
    joint = joint_scene_bootstrap(a, b, replicates=250, seed=5)
    paired = paired_scene_bootstrap(a, b, replicates=250, seed=5)
    assert joint["method"] == "percentile" and joint["seed_std"] is None
    for key in ("diff", "lo", "hi"):
        assert joint[key] == pytest.approx(paired[key], abs=1e-12)
    assert joint["std"] == pytest.approx(paired["std"], abs=1e-12)


def test_bad_input_is_refused_by_name(records):
    with pytest.raises(ValueError, match="as many entries"):
        joint_scene_bootstrap([[records[0]]], [], replicates=10)
    with pytest.raises(ValueError, match=">= 2 replicates"):
        joint_scene_bootstrap([[records[0]]], [[records[1]]], replicates=1)
    with pytest.raises(ValueError, match="level"):
        joint_interval([1.0], [0.0, 1.0], level=1.5)
    with pytest.raises(ValueError, match="NaN"):
        joint_interval([float("nan")], [0.0, 1.0])
