"""Seed-paired comparisons and the AP by wedge group over seeds (eval/paired.py)."""

from __future__ import annotations

import statistics

import pytest

from safemap_geo.eval.paired import (
    cmap_summary,
    cmap_to_markdown,
    comparisons_to_markdown,
    draw_means,
    paired_difference,
    seed_means,
    wedge_summary,
    wedge_to_markdown,
)

CAMS = ("CAM_FRONT", "CAM_BACK")


def _rows(model, seed, full, missing, persistent=None):
    rows = [{"model": model, "condition": "full", "mAP": full, "seed": seed}]
    rows += [
        {"model": model, "condition": f"missing:{c}", "mAP": m, "seed": seed} for c, m in zip(CAMS, missing)
    ]
    for c, m in zip(CAMS, persistent or ()):
        rows.append({"model": model, "condition": f"persistent:{c}", "mAP": m, "seed": seed})
    return rows


@pytest.fixture
def rows():
    out = []
    out += _rows("a", 0, 0.50, (0.40, 0.30), (0.35, 0.20))
    out += _rows("a", 1, 0.52, (0.44, 0.32), (0.37, 0.25))
    out += _rows("a", 2, 0.51, (0.42, 0.36))
    out += _rows("b", 0, 0.49, (0.38, 0.28), (0.30, 0.10))
    out += _rows("b", 1, 0.50, (0.40, 0.30), (0.31, 0.15))
    out += _rows("b", 3, 0.48, (0.30, 0.30))
    return out


def test_seed_means_average_the_conditions_and_drop_incomplete_seeds(rows):
    assert seed_means(rows, "a", ["missing:CAM_FRONT", "missing:CAM_BACK"]) == pytest.approx(
        {0: 0.35, 1: 0.38, 2: 0.39}
    )
    # seed 2 of "a" has no persistent rows: it is left out, not averaged over what it has
    assert set(seed_means(rows, "a", ["persistent:CAM_FRONT", "persistent:CAM_BACK"])) == {0, 1}


def test_paired_difference_pairs_by_seed(rows):
    c = paired_difference(rows, "a", "b", "missing")
    assert c["seeds"] == [0, 1]  # seeds both have
    assert c["unpaired"] == ["s2", "s3"]
    assert c["diffs"] == pytest.approx([2.0, 3.0])  # (35 - 33), (38 - 35) points
    assert c["mean"] == pytest.approx(2.5)
    assert c["std"] == pytest.approx(statistics.stdev([2.0, 3.0]))
    assert c["a_mean"] == pytest.approx(36.5) and c["b_mean"] == pytest.approx(34.0)
    assert c["met"] is None


def test_paired_difference_with_named_conditions_and_a_target(rows):
    front = paired_difference(rows, "a", "b", ["persistent:CAM_FRONT"], target=3.0)
    assert front["diffs"] == pytest.approx([5.0, 6.0]) and front["met"] is True
    back = paired_difference(rows, "a", "b", ["persistent:CAM_BACK"], target=12.0)
    assert back["mean"] == pytest.approx(10.0) and back["met"] is False


def test_paired_difference_one_seed_has_no_std_and_errors_name_the_problem(rows):
    c = paired_difference([r for r in rows if r["seed"] == 0], "a", "b", "full")
    assert c["diffs"] == pytest.approx([1.0]) and c["std"] is None
    with pytest.raises(ValueError, match="no 'persistent' condition"):
        paired_difference([r for r in rows if "persistent" not in r["condition"]], "a", "b", "persistent")
    with pytest.raises(ValueError, match="conditions must be one of"):
        paired_difference(rows, "a", "b", "missng")
    none = paired_difference(rows, "a", "nobody", "missing")
    assert none["seeds"] == [] and none["mean"] is None


def test_comparisons_markdown_states_per_seed_values_and_the_target(rows):
    text = comparisons_to_markdown(
        [
            paired_difference(rows, "a", "b", "missing"),
            paired_difference(rows, "a", "b", ["persistent:CAM_FRONT"], 3.0),
        ]
    )
    assert "| a − b | missing |" in text
    assert "+2.5 ± 0.7" in text and "s0: +2.0, s1: +3.0" in text
    assert "(target +3.0: met)" in text


def _wedge(model, seed, values):
    rows = []
    for (cond, group), (m, n) in values.items():
        rows.append({"condition": cond, "group": group, "mAP": m, "AP": {}, "num_gt": n})
    return {"model": model, "seed": seed, "rows": rows}


def test_wedge_summary_weights_cameras_by_their_gt_then_means_over_seeds():
    docs = [
        _wedge(
            "a",
            0,
            {
                ("missing:CAM_FRONT", "outside"): (0.6, 10),
                ("missing:CAM_BACK", "outside"): (0.4, 20),
                ("missing:CAM_FRONT", "mostly-unseen"): (None, 0),
                ("persistent:CAM_FRONT", "outside"): (0.9, 5),
            },
        ),
        _wedge(
            "a",
            1,
            {
                ("missing:CAM_FRONT", "outside"): (0.7, 10),
                ("missing:CAM_BACK", "outside"): (0.5, 20),
                ("missing:CAM_BACK", "inside-unseen"): (0.2, 4),  # a file of the group's earlier name
            },
        ),
    ]
    got = {(w["model"], w["group"]): w for w in wedge_summary(docs)}
    seeds = [(60 * 10 + 40 * 20) / 30, (70 * 10 + 50 * 20) / 30]  # cameras weighted by their GT
    assert got[("a", "outside")]["mean"] == pytest.approx(statistics.fmean(seeds))
    assert got[("a", "outside")]["std"] == pytest.approx(statistics.stdev(seeds))
    assert got[("a", "outside")]["num_gt"] == pytest.approx(15.0)
    assert got[("a", "mostly-unseen")]["seeds"] == 1  # seed 0 had no GT in that group
    persistent = wedge_summary(docs, "persistent")
    assert [(w["group"], w["mean"]) for w in persistent] == [("outside", pytest.approx(90.0))]
    table = wedge_to_markdown(wedge_summary(docs))
    assert "| a | 20.0 (n 4) | 51.7 ± 7.1 (n 15) | 2 |" in table


def _draw(model, seed, reference, front, back):
    return [
        {"model": model, "condition": f"missing:{c}", "mAP": m, "seed": seed, "reference": reference}
        for c, m in zip(CAMS, (front, back))
    ]


def test_two_runs_of_one_draw_are_refused_by_model_seed_and_condition():
    rows = _draw("a", 0, "ref1", 0.4, 0.3) + _draw("b", 0, "ref1", 0.3, 0.3)
    rows.append({"model": "a", "condition": "missing:CAM_BACK", "mAP": 0.9, "seed": 0, "reference": "ref1"})
    with pytest.raises(ValueError, match="'a' has two rows for seed 0 .*'missing:CAM_BACK'"):
        paired_difference(rows, "a", "b", "missing")
    old = [{k: v for k, v in r.items() if k != "reference"} for r in rows]  # rows without a reference
    with pytest.raises(ValueError, match="two rows for seed 0"):
        seed_means(old, "a", ["missing:CAM_FRONT", "missing:CAM_BACK"])


def test_draws_of_one_seed_from_different_references_pair_only_with_their_own():
    rows = _draw("a", 0, "ref1", 0.40, 0.30) + _draw("b", 0, "ref1", 0.38, 0.28)  # draw 1: +2
    rows += _draw("a", 0, "ref2", 0.50, 0.50) + _draw("b", 0, "ref2", 0.40, 0.40)  # draw 2: +10
    rows += _draw("a", 1, "ref1", 0.60, 0.60)  # no b: unpaired
    c = paired_difference(rows, "a", "b", "missing")
    assert c["draws"] == [("ref1", 0), ("ref2", 0)] and c["seeds"] == [0, 0]
    assert c["diffs"] == pytest.approx([2.0, 10.0])  # not (40+50)/2 - (38+40)/2 mixed across references
    assert c["unpaired"] == ["s1@ref1"]
    assert set(draw_means(rows, "b", ["missing:CAM_FRONT"])) == {("ref1", 0), ("ref2", 0)}
    with pytest.raises(ValueError, match="seed 0 from two references"):
        seed_means(rows, "a", ["missing:CAM_FRONT"])
    assert "s0@ref1: +2.0, s0@ref2: +10.0" in comparisons_to_markdown([c])


def test_comparisons_markdown_labels_a_line_and_says_where_the_interval_lies(rows):
    c = paired_difference(rows, "a", "b", "missing")
    lines = [
        {**c, "label": "own read", "scene": {"lo": 0.5, "hi": 4.0}},
        {**c, "scene": {"lo": -0.5, "hi": 4.0}},
        {**c, "scene": None},
    ]
    text = comparisons_to_markdown(lines)
    assert "| own read: a − b |" in text and "[+0.5, +4.0] (above 0)" in text
    assert "[-0.5, +4.0] (holds 0)" in text and text.count("| - |") == 1


def test_cmap_summary_pools_the_full_rows_over_draws_and_refuses_duplicates():
    def row(model, seed, cmap, same, condition="full"):
        return {
            "model": model,
            "condition": condition,
            "mAP": 0.5,
            "seed": seed,
            "metrics": {"cmap": {"mAP": cmap, "mAP_same_predictions": same}},
        }

    rows = [row("t", 0, 0.30, 0.32), row("t", 1, 0.34, 0.36), row("t", 2, 0.9, 0.9, "missing:CAM_BACK")]
    rows.append({"model": "s", "condition": "full", "mAP": 0.4, "seed": 0})  # no C-mAP scored
    (only,) = cmap_summary(rows)
    assert only["model"] == "t" and only["draws"] == 2
    assert only["mean"] == pytest.approx(32.0) and only["same_predictions"] == pytest.approx(34.0)
    assert only["std"] == pytest.approx(statistics.stdev([30.0, 34.0]))
    assert "| t | 32.0 ± 2.8 | 34.0 | 2 |" in cmap_to_markdown([only])
    with pytest.raises(ValueError, match="two full rows with C-mAP"):
        cmap_summary([*rows, row("t", 1, 0.1, 0.1)])
