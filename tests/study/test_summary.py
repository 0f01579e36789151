"""The study summary: draws paired by reference and seed, the joint interval, the temporal own read."""

from __future__ import annotations

import numpy as np
import pytest
from vector_scenes import random_scene

from safemap_geo.eval.bootstrap import write_match_file
from safemap_geo.eval.chamfer_ap import evaluate
from safemap_geo.eval.joint_bootstrap import joint_scene_bootstrap
from safemap_geo.eval.report import write_json_atomic
from safemap_geo.study import plan
from safemap_geo.study.summary import SCENE_REPLICATES, summarize_study

ARMS = ("temporal-ray-gpvr", "safemap-ray+bevfusion")
CAMS = ("CAM_FRONT", "CAM_BACK")


def test_the_temporal_modules_own_read_is_listed_per_camera():
    compare = plan.load_study("decisive")["compare"]
    own = [c for c in compare if (c["a"], c["b"]) == ARMS]
    assert [c["conditions"] for c in own] == [["persistent:CAM_FRONT"], ["persistent:CAM_BACK"], "persistent"]
    assert all(c["label"] == "temporal module's own read" for c in own)


def _study(tmp_path, reference="r1"):
    preds, gts = random_scene(8, num_samples=15)
    rng = np.random.default_rng(1)
    rows, records = [], {}
    for model in ARMS:
        for seed in (0, 1, 2):
            recs = {}
            for cam in CAMS:
                noisy = [{**p, "scores": list(rng.permutation(p["scores"]))} for p in preds]
                out = evaluate(noisy, gts, return_matches=True)
                recs[f"persistent:{cam}"] = out["matches"]
                row = {"model": model, "condition": f"persistent:{cam}", "mAP": out["mAP"], "seed": seed}
                rows.append({**row, "reference": "r1"})
            records[(model, seed)] = recs
            meta = {"model": model, "seed": seed, "reference": reference}
            write_match_file(tmp_path / f"matches_{model}-s{seed}.npz", recs, list(range(15)), meta)
    write_json_atomic(tmp_path / "report.json", {"results": rows, "summary": {}})
    return records


def test_summary_labels_the_own_read_and_gives_the_joint_interval(tmp_path):
    records = _study(tmp_path)
    text = summarize_study(plan.load_study("decisive"), str(tmp_path))
    line = next(
        x
        for x in text.splitlines()
        if "own read: temporal-ray-gpvr − safemap-ray+bevfusion | persistent:CAM_BACK" in x
    )
    want = joint_scene_bootstrap(
        [[records[(ARMS[0], s)]["persistent:CAM_BACK"]] for s in (0, 1, 2)],
        [[records[(ARMS[1], s)]["persistent:CAM_BACK"]] for s in (0, 1, 2)],
        SCENE_REPLICATES,
        groups=[str(i) for i in range(15)],
    )
    assert f"[{want['lo']:+.1f}, {want['hi']:+.1f}]" in line and "s0@r1" in line and line.endswith("| 3 |")
    assert "t(n-1) x sqrt(seed std^2 / n + scene variance)" in text


def test_match_records_of_another_reference_are_refused(tmp_path):
    _study(tmp_path, reference="r2")
    with pytest.raises(ValueError, match="comes from reference r2, the report's rows of seed 0 from r1"):
        summarize_study(plan.load_study("decisive"), str(tmp_path))
