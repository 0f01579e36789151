"""Scene bootstrap: the weighted mAP reproduces evaluate on the resampled data set; pairing; validation."""

from __future__ import annotations

import numpy as np
import pytest
from vector_scenes import random_scene

from safemap_geo.eval.bootstrap import check_matches, paired_scene_bootstrap, scene_weights, weighted_map
from safemap_geo.eval.chamfer_ap import evaluate


def _matches(preds, gts):
    return evaluate(preds, gts, return_matches=True)


def test_match_record_layout():
    preds, gts = random_scene(3, num_samples=6)
    out = _matches(preds, gts)
    m = out["matches"]
    n = sum(len(p["labels"]) for p in preds)
    assert m["tp"].shape == (3, n) and m["tp"].dtype == bool
    assert m["gt_counts"].shape == (6, 3)
    assert m["gt_counts"].sum() == sum(len(g["labels"]) for g in gts)
    assert list(m["thresholds"]) == [0.5, 1.0, 1.5]
    assert "matches" not in evaluate(preds, gts)


@pytest.mark.parametrize("seed", range(6))
def test_unit_weights_give_evaluates_map(seed):
    preds, gts = random_scene(seed, num_samples=8)
    out = _matches(preds, gts)
    assert weighted_map(out["matches"], np.ones(8))[0] == pytest.approx(out["mAP"], abs=1e-12)


@pytest.mark.parametrize("seed", range(6))
def test_resampled_weights_give_the_map_of_the_resampled_data_set(seed):
    preds, gts = random_scene(100 + seed, num_samples=10)
    m = _matches(preds, gts)["matches"]
    w = scene_weights(10, 4, seed=seed)
    got = weighted_map(m, w)
    for row, value in zip(w, got):
        idx = np.repeat(np.arange(10), row)  # the resampled data set, each scene as often as it was drawn
        expected = evaluate([preds[i] for i in idx], [gts[i] for i in idx])["mAP"]
        assert value == pytest.approx(expected, abs=1e-12)


def test_zero_weight_drops_a_scene():
    preds, gts = random_scene(7, num_samples=6)
    m = _matches(preds, gts)["matches"]
    w = np.array([1, 1, 0, 1, 1, 1])
    keep = [0, 1, 3, 4, 5]
    expected = evaluate([preds[i] for i in keep], [gts[i] for i in keep])["mAP"]
    assert weighted_map(m, w)[0] == pytest.approx(expected, abs=1e-12)


def test_scene_weights_are_seeded_multinomial_draws():
    w = scene_weights(50, 20, seed=4)
    assert w.shape == (20, 50) and np.all(w.sum(axis=1) == 50)
    assert np.array_equal(w, scene_weights(50, 20, seed=4))
    assert not np.array_equal(w, scene_weights(50, 20, seed=5))


def test_paired_bootstrap_of_a_model_against_itself_is_zero():
    preds, gts = random_scene(11, num_samples=12)
    m = _matches(preds, gts)["matches"]
    out = paired_scene_bootstrap([[m]], [[m]], replicates=50)
    assert out["diff"] == 0.0 and out["lo"] == 0.0 and out["hi"] == 0.0 and out["std"] == 0.0


def test_paired_bootstrap_difference_and_interval():
    rng = np.random.default_rng(0)
    preds, gts = random_scene(21, num_samples=30)
    a = _matches(preds, gts)
    # model b: the same predictions with their confidences shuffled within each sample (a worse ranking)
    shuffled = [{**p, "scores": list(rng.permutation(p["scores"]))} for p in preds]
    b = _matches(shuffled, gts)
    out = paired_scene_bootstrap([[a["matches"]]], [[b["matches"]]], replicates=200, seed=1)
    assert out["diff"] == pytest.approx(100 * (a["mAP"] - b["mAP"]), abs=1e-9)
    assert out["lo"] <= out["hi"] and out["std"] > 0
    assert out["replicates"] == 200 and out["num_scenes"] == 30
    # the same draws for a and b: it is reproducible, and unpaired noise would be wider than paired
    memo: dict = {}
    assert out == paired_scene_bootstrap(
        [[a["matches"]]], [[b["matches"]]], replicates=200, seed=1, memo=memo
    )
    assert len(memo) == 2  # each record rescored once; a second call reads the memo
    assert out == paired_scene_bootstrap(
        [[a["matches"]]], [[b["matches"]]], replicates=200, seed=1, memo=memo
    )
    w = scene_weights(30, 200, seed=1)
    unpaired = 100 * (
        weighted_map(a["matches"], w) - weighted_map(b["matches"], scene_weights(30, 200, seed=2))
    )
    assert out["std"] < np.std(unpaired, ddof=1)


def test_paired_bootstrap_refuses_other_scenes_and_bad_arguments():
    preds, gts = random_scene(31, num_samples=6)
    m = _matches(preds, gts)["matches"]
    other = _matches(*random_scene(32, num_samples=6))["matches"]
    with pytest.raises(ValueError, match="same scenes"):
        paired_scene_bootstrap([[m]], [[other]])
    with pytest.raises(ValueError, match="as many entries"):
        paired_scene_bootstrap([[m]], [])
    with pytest.raises(ValueError, match="conditions"):
        paired_scene_bootstrap([[m, m]], [[m]])
    with pytest.raises(ValueError, match="level"):
        paired_scene_bootstrap([[m]], [[m]], level=1.5)


def test_bad_match_records_and_weights_are_named():
    preds, gts = random_scene(41, num_samples=4)
    m = _matches(preds, gts)["matches"]
    with pytest.raises(ValueError, match="missing \\['tp'\\]"):
        check_matches({k: v for k, v in m.items() if k != "tp"})
    with pytest.raises(ValueError, match="NaN"):
        check_matches({**m, "scores": np.full_like(m["scores"], np.nan)})
    with pytest.raises(ValueError, match="weights must be"):
        weighted_map(m, np.ones(3))
    with pytest.raises(ValueError, match="non-negative"):
        weighted_map(m, -np.ones(4))
    with pytest.raises(ValueError, match="num_samples"):
        scene_weights(0, 5)


def test_match_file_round_trip_and_corrupt_files(tmp_path):
    from safemap_geo.eval.bootstrap import read_match_file, write_match_file

    preds, gts = random_scene(51, num_samples=5)
    records = {
        "full": _matches(preds, gts)["matches"],
        "missing:CAM_BACK": _matches(preds[::-1], gts)["matches"],
    }
    path = write_match_file(tmp_path / "m.npz", records, [10, 11, 12, 13, 14], {"model": "x", "seed": 0})
    back = read_match_file(path)
    assert list(back["records"]) == ["full", "missing:CAM_BACK"]
    assert back["keys"].tolist() == [10, 11, 12, 13, 14] and back["meta"] == {"model": "x", "seed": 0}
    assert back["scenes"].tolist() == ["10", "11", "12", "13", "14"]  # default: every sample its own scene
    scened = write_match_file(tmp_path / "s.npz", records, [1, 2, 3, 4, 5], scenes=["a", "a", "b", "b", "c"])
    assert read_match_file(scened)["scenes"].tolist() == ["a", "a", "b", "b", "c"]
    for name, rec in records.items():
        assert weighted_map(back["records"][name], np.ones(5))[0] == weighted_map(rec, np.ones(5))[0]
    assert not list(tmp_path.glob(".m.npz.*"))  # written through a temporary file
    with pytest.raises(ValueError, match="keys"):
        write_match_file(tmp_path / "bad.npz", records, [1, 2, 3])
    data = bytearray(path.read_bytes())
    data[len(data) // 3 : len(data) // 3 + 40] = b"x" * 40  # a zip whose compressed data is damaged
    (tmp_path / "damaged.npz").write_bytes(bytes(data))
    with pytest.raises(ValueError, match="damaged.npz: not a readable match file"):
        read_match_file(tmp_path / "damaged.npz")
    (tmp_path / "broken.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="broken.npz: not a readable match file"):
        read_match_file(tmp_path / "broken.npz")
    with pytest.raises(ValueError, match="no such match file"):
        read_match_file(tmp_path / "absent.npz")


def test_a_score_tie_inside_a_sample_is_ranked_as_one_block_of_its_copies():
    from vector_scenes import gt, line, pred

    # one GT; a TP and a far FP tied at 0.5. Twice the sample: the weights rank TP, TP, FP, FP (AP 1), where
    # evaluate on the repeated list interleaves the copies: TP, FP, TP, FP (the documented difference)
    preds = [pred([line(0, 0, 10, 0), line(0, 20, 10, 20)], [0, 0], [0.5, 0.5])]
    gts = [gt([line(0, 0, 10, 0)], [0])]
    m = _matches(preds, gts)["matches"]
    assert weighted_map(m, np.array([2]))[0] == pytest.approx(1.0)
    assert evaluate(preds * 2, gts * 2)["mAP"] == pytest.approx(5 / 6)
    assert weighted_map(m, np.array([1]))[0] == pytest.approx(evaluate(preds, gts)["mAP"])


def test_scene_groups_are_drawn_together():
    groups = ["a", "a", "b", "c", "c", "c"]
    w = scene_weights(6, 200, seed=3, groups=groups)
    assert np.all(w[:, 0] == w[:, 1]) and np.all(w[:, 3] == w[:, 4]) and np.all(w[:, 4] == w[:, 5])
    assert np.all(w[:, [0, 2, 3]].sum(axis=1) == 3)  # three scenes drawn per replicate
    assert np.array_equal(scene_weights(6, 50, seed=1), scene_weights(6, 50, seed=1, groups=np.arange(6)))
    with pytest.raises(ValueError, match="groups must be"):
        scene_weights(6, 5, groups=["a"])
    preds, gts = random_scene(61, num_samples=6)
    m = _matches(preds, gts)["matches"]
    out = paired_scene_bootstrap([[m]], [[m]], replicates=20, groups=groups)
    assert out["num_scenes"] == 3 and out["num_samples"] == 6


def test_the_memo_is_never_fooled_by_a_reused_id():
    preds, gts = random_scene(71, num_samples=8)
    m = _matches(preds, gts)["matches"]
    other = _matches([{**p, "scores": list(reversed(p["scores"]))} for p in preds], gts)["matches"]
    expected = paired_scene_bootstrap([[m]], [[other]], replicates=30)
    memo: dict = {}
    for _ in range(20):  # fresh copies each time: CPython reuses the ids of the freed ones
        assert paired_scene_bootstrap([[{**m}]], [[{**other}]], replicates=30, memo=memo) == expected


def test_impossible_match_records_are_refused():
    preds, gts = random_scene(81, num_samples=4)
    m = _matches(preds, gts)["matches"]
    with pytest.raises(ValueError, match="sample must be integers"):
        check_matches({**m, "sample": m["sample"].astype(float)})
    with pytest.raises(ValueError, match="non-negative"):
        check_matches({**m, "gt_counts": -m["gt_counts"] - 1})
    with pytest.raises(ValueError, match="more true positives than GT"):
        check_matches({**m, "tp": np.ones_like(m["tp"]), "gt_counts": np.zeros_like(m["gt_counts"])})
    with pytest.raises(ValueError, match="need sample"):
        check_matches({**m, "sample": np.int64(0)})
