"""Per-scene CSV results (eval/scene_csv.py): the AP recomputed from them equals the records' exactly."""

from __future__ import annotations

import gzip

import numpy as np
import pytest
from vector_scenes import random_scene

from safemap_geo.eval.bootstrap import scene_weights, weighted_map
from safemap_geo.eval.chamfer_ap import evaluate
from safemap_geo.eval.scene_csv import (
    read_predictions_csv,
    read_scene_folder,
    records_to_csv,
    write_scene_folder,
)


def _tied(preds, rng):
    """The predictions with scores that differ below the CSV's rounding (1e-3): rounding ties them."""
    out = []
    for p in preds:
        base = np.round(rng.uniform(0, 1, len(p["scores"])), 2)
        out.append({**p, "scores": list(base + rng.uniform(0, 4e-4, len(base)))})
    return out


@pytest.mark.parametrize("seed", range(4))
def test_rounded_and_pruned_rows_give_the_same_ap_under_any_scene_weights(seed):
    preds, gts = random_scene(200 + seed, num_samples=30)
    rec = evaluate(_tied(preds, np.random.default_rng(seed)), gts, return_matches=True)
    text = records_to_csv({"full": rec["matches"]})
    back = read_predictions_csv(text, rec["matches"]["gt_counts"], ["full"])["full"]
    assert weighted_map(back, np.ones(30))[0] == pytest.approx(rec["mAP"], abs=1e-9)
    w = scene_weights(30, 40, seed=seed)
    assert np.abs(weighted_map(back, w) - weighted_map(rec["matches"], w)).max() <= 1e-9
    assert len(back["scores"]) <= len(rec["matches"]["scores"])  # the tails after the last TP are dropped
    assert all(len(s.split(".")[1]) == 3 for s in (line.split(",")[3] for line in text.splitlines()[1:]))


def test_pruning_drops_what_follows_the_last_true_positive_only():
    rec = {
        "sample": np.array([0, 0, 1, 1]),
        "labels": np.array([0, 0, 0, 1]),
        "scores": np.array([0.9, 0.2, 0.5, 0.7]),
        "tp": np.array([[True, False, False, False], [True, False, True, False]]),
        "gt_counts": np.array([[1, 0], [1, 1]]),
    }
    lines = records_to_csv({"c": rec}).splitlines()
    # class 0 in rank order up to its last TP (0.5, a TP at the second threshold); 0.2 and class 1 dropped
    assert lines == ["c,sample,label,score,tp", "0,0,0,0.900,11", "0,1,0,0.500,01"]
    back = read_predictions_csv("\n".join(lines), rec["gt_counts"], ["c", "none"])
    assert weighted_map(back["c"], np.ones(2))[0] == pytest.approx(weighted_map(rec, np.ones(2))[0])
    assert weighted_map(back["none"], np.ones(2))[0] == 0.0  # a listed condition without lines: no TP


def test_folder_round_trip_and_refusals(tmp_path):
    preds, gts = random_scene(9, num_samples=12)
    records = {c: evaluate(preds, gts, return_matches=True)["matches"] for c in ("full", "missing:CAM_BACK")}
    run = {"records": records, "keys": np.arange(12) + 100, "scenes": [str(i) for i in range(12)]}
    metas = [{"model": "a", "seed": 0, "reference": "r1", "split": "test", "data_seed": 42}, {"model": "b"}]
    write_scene_folder(tmp_path, [{**run, "meta": m} for m in metas])
    data = read_scene_folder(tmp_path)
    assert [r["meta"]["model"] for r in data["runs"]] == ["a", "b"] and data["keys"][0] == 100
    assert data["runs"][0]["meta"]["seed"] == 0 and data["runs"][1]["meta"]["seed"] is None
    assert list(data["runs"][0]["records"]) == ["full", "missing:CAM_BACK"]
    with pytest.raises(ValueError, match="two runs write a-s0.csv.gz"):
        write_scene_folder(tmp_path / "x", [{**run, "meta": metas[0]}] * 2)
    with pytest.raises(ValueError, match="other scenes"):
        write_scene_folder(
            tmp_path / "y", [{**run, "meta": metas[0]}, {**run, "keys": np.arange(12), "meta": metas[1]}]
        )
    # compressed without a time stamp: the same records give the same bytes; a plain CSV reads the same
    first = (tmp_path / "a-s0.csv.gz").read_bytes()
    write_scene_folder(tmp_path / "again", [{**run, "meta": m} for m in metas])
    assert (tmp_path / "again" / "a-s0.csv.gz").read_bytes() == first
    (tmp_path / "plain").mkdir()
    (tmp_path / "plain" / "gt.csv").write_bytes((tmp_path / "gt.csv").read_bytes())
    (tmp_path / "plain" / "runs.csv").write_text(
        (tmp_path / "runs.csv").read_text().replace(".csv.gz", ".csv")
    )
    for name in ("a-s0", "b"):
        text = gzip.decompress((tmp_path / f"{name}.csv.gz").read_bytes())
        (tmp_path / "plain" / f"{name}.csv").write_bytes(text)
    plain = read_scene_folder(tmp_path / "plain")
    for got, want in zip(plain["runs"], data["runs"], strict=True):
        for c in want["records"]:
            assert all(
                np.array_equal(got["records"][c][k], want["records"][c][k]) for k in want["records"][c]
            )
    runs_csv = (tmp_path / "runs.csv").read_text().replace("a-s0.csv.gz", "a-s0.csv")
    (tmp_path / "runs.csv").write_text(runs_csv)
    (tmp_path / "a-s0.csv").write_text("c,sample,label,score,tp\n0,0,0,0.5,1x\n")
    with pytest.raises(ValueError, match="a-s0.csv, line 2: malformed"):
        read_scene_folder(tmp_path)
    (tmp_path / "b.csv.gz").write_bytes(b"not gzip")
    runs_csv = runs_csv.replace("a-s0.csv", "a-s0.csv.gz")
    (tmp_path / "runs.csv").write_text(runs_csv)
    with pytest.raises(ValueError, match="b.csv.gz: not a readable gzip file"):
        read_scene_folder(tmp_path)
    with pytest.raises(ValueError, match="no gt.csv"):
        read_scene_folder(tmp_path / "nowhere")


def test_keep_others_adds_runs_beside_the_listed_ones_and_refuses_other_scenes(tmp_path):
    preds, gts = random_scene(3, num_samples=6)
    run = {
        "records": {"full": evaluate(preds, gts, return_matches=True)["matches"]},
        "keys": np.arange(6),
        "scenes": [str(i) for i in range(6)],
    }
    write_scene_folder(
        tmp_path, [{**run, "meta": {"model": "a", "seed": 0}}, {**run, "meta": {"model": "b"}}]
    )
    write_scene_folder(tmp_path, [{**run, "meta": {"model": "b"}}], keep_others=True)
    assert [r["meta"]["model"] for r in read_scene_folder(tmp_path)["runs"]] == ["a", "b"]
    write_scene_folder(tmp_path, [{**run, "meta": {"model": "c", "seed": 1}}], keep_others=True)
    assert [r["meta"]["model"] for r in read_scene_folder(tmp_path)["runs"]] == ["a", "b", "c"]
    with pytest.raises(ValueError, match="runs of other scenes"):
        write_scene_folder(
            tmp_path, [{**run, "keys": np.arange(6) + 1, "meta": {"model": "d"}}], keep_others=True
        )
    write_scene_folder(
        tmp_path, [{**run, "meta": {"model": "c", "seed": 1}}]
    )  # without keep_others: only its runs
    assert [r["meta"]["model"] for r in read_scene_folder(tmp_path)["runs"]] == ["c"]
