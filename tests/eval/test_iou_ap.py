"""IoU AP (MapTRv2's buffered-line IoU), threshold sets and the default Chamfer AP's reference numbers."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import shapely
from vector_scenes import gt, line, pred, random_scene

from safemap_geo.eval.chamfer_ap import evaluate
from safemap_geo.eval.iou import IOU_BUFFER, iou_matrix
from safemap_geo.eval.matching import average_precision
from safemap_geo.eval.thresholds import IOU_THRESHOLDS, THRESHOLD_SETS, threshold_set

GOLDEN = Path(__file__).parent / "data" / "chamfer_default_golden.json"


def oracle_iou_ap(predictions, ground_truth, thresholds=IOU_THRESHOLDS, num_classes=3):
    """MapTR's IoU AP written out per pair with shapely: resample to 100 points, 1 m flat/mitre buffers,
    IoU = intersection area / union area, greedy matching per sample and class, VOC area AP."""

    def resample(p):
        ls = shapely.LineString(p)
        return shapely.LineString([ls.interpolate(d) for d in np.linspace(0, ls.length, 100)])

    def buf(p):
        return resample(p).buffer(IOU_BUFFER, cap_style="flat", join_style="mitre")

    aps = np.zeros((len(thresholds), num_classes))
    for c in range(num_classes):
        for ti, thr in enumerate(thresholds):
            records, num_gts = [], 0
            for p, g in zip(predictions, ground_truth):
                gb = [buf(q) for q, lab in zip(g["pts"], g["labels"]) if lab == c]
                num_gts += len(gb)
                cand = [(s, buf(q)) for q, lab, s in zip(p["pts"], p["labels"], p["scores"]) if lab == c]
                taken = np.zeros(len(gb), dtype=bool)
                for s, pb in sorted(cand, key=lambda x: -x[0]):
                    ious = [
                        pb.intersection(b).area / pb.union(b).area if pb.intersects(b) else 0.0 for b in gb
                    ]
                    j = int(np.argmax(ious)) if ious else -1
                    ok = j >= 0 and ious[j] >= thr and not taken[j]
                    if ok:
                        taken[j] = True
                    records.append((s, ok))
            records.sort(key=lambda x: -x[0])
            tp = np.array([r[1] for r in records], dtype=bool)
            eps = np.finfo(np.float32).eps
            ctp, cfp = np.cumsum(tp), np.cumsum(~tp)
            aps[ti, c] = average_precision(ctp / max(num_gts, eps), ctp / np.maximum(ctp + cfp, eps))
    return aps


def test_hand_computed_iou():
    """Two parallel 10 m lines 1 m apart: 2 m wide buffers of 20 m^2 sharing a 10 m x 1 m strip -> 10/30."""
    m = iou_matrix([line(0, 1, 10, 1)], [line(0, 0, 10, 0), line(0, 5, 10, 5), line(20, 0, 30, 0)])
    np.testing.assert_allclose(m, [[1 / 3, 0.0, 0.0]], atol=1e-12)
    # half overlapping along the line: buffers 2 x 10 sharing 2 x 5 -> 10 / 30
    assert iou_matrix([line(5, 0, 15, 0)], [line(0, 0, 10, 0)])[0, 0] == pytest.approx(1 / 3)
    # the same line in reverse order has IoU 1
    assert iou_matrix([line(10, 0, 0, 0)], [line(0, 0, 10, 0)])[0, 0] == pytest.approx(1.0)


def test_hand_computed_iou_ap():
    """One GT, a prediction at IoU 1/3 (misses every threshold) and one at IoU 0.6 (TP up to 0.6)."""
    g = [gt([line(0, 0, 10, 0)], [0])]
    p = [pred([line(0, 1, 10, 1), line(0, 0.5, 10, 0.5)], [0, 0], [0.9, 0.8])]
    # offset 0.5 m: intersection 10 x 1.5, union 10 x 2.5 -> IoU 0.6
    r = evaluate(p, g, metric="iou")
    assert r["threshold_set"] == "iou" and r["metric"] == "iou"
    for t in IOU_THRESHOLDS:
        # ranked: FP (IoU 1/3), then TP when 0.6 >= t: precision 1/2 at recall 1 -> AP 0.5
        assert r["AP_thr"]["divider"][t] == pytest.approx(0.5 if t <= 0.6 else 0.0), t
    assert r["AP"]["divider"] == pytest.approx(0.5 * 3 / 10)


@pytest.mark.parametrize("seed", range(12))
def test_iou_ap_matches_the_shapely_oracle(seed):
    preds, gts = random_scene(seed, num_samples=6)
    r = evaluate(preds, gts, metric="iou")
    aps = oracle_iou_ap(preds, gts)
    for c, name in enumerate(r["class_names"]):
        for ti, t in enumerate(IOU_THRESHOLDS):
            assert abs(r["AP_thr"][name][t] - aps[ti, c]) <= 1e-6, (name, t)


def test_iou_ap_of_perfect_predictions_is_one():
    preds, gts = random_scene(3, num_samples=5)
    perfect = [pred(g["pts"], g["labels"], np.linspace(1, 0.5, len(g["pts"]))) for g in gts]
    r = evaluate(perfect, gts, metric="iou")
    assert r["mAP"] == pytest.approx(1.0)


def test_default_chamfer_ap_reproduces_the_reference_numbers():
    """The default evaluation (no metric or thresholds given) gives the reference numbers exactly."""
    ref = json.loads(GOLDEN.read_text())
    assert len(ref["results"]) == 24
    for case in ref["results"]:
        preds, gts = random_scene(case["seed"], num_samples=case["num_samples"])
        r = evaluate(preds, gts)
        assert r["mAP"] == case["mAP"]
        assert r["AP"] == case["AP"]
        assert {c: {repr(t): v for t, v in d.items()} for c, d in r["AP_thr"].items()} == case["AP_thr"]
        assert {repr(t): v for t, v in r["mAP_thr"].items()} == case["mAP_thr"]
        assert {c: {repr(t): v for t, v in d.items()} for c, d in r["recall"].items()} == case["recall"]
        assert r["num_gts"] == case["num_gts"] and r["num_preds"] == case["num_preds"]
        assert r["threshold_set"] == "maptr"
        assert evaluate(preds, gts, thresholds="maptr")["mAP"] == case["mAP"]


def test_threshold_sets():
    assert threshold_set(None, "chamfer") == ("maptr", (0.5, 1.0, 1.5))
    assert threshold_set("strict") == ("strict", (0.2, 0.5, 1.0))
    assert threshold_set("long_range") == ("long_range", (1.0, 1.5, 2.0))
    assert threshold_set([1.0, 0.5, 1.5][::-1]) == ("custom:1.5,0.5,1", (1.5, 0.5, 1.0))
    assert threshold_set([0.5, 1.0, 1.5]) == ("maptr", THRESHOLD_SETS["maptr"])
    assert threshold_set(None, "iou")[1] == (0.5, 0.55, 0.6, 0.65, 0.7, 0.75, 0.8, 0.85, 0.9, 0.95)
    with pytest.raises(ValueError, match="unknown threshold set"):
        threshold_set("loose")
    with pytest.raises(ValueError, match="not a set of the 'chamfer'"):
        threshold_set("iou", "chamfer")
    with pytest.raises(ValueError, match=r"IoU thresholds must be non-empty and in \(0, 1\]"):
        threshold_set([0.5, 1.5], "iou")
    with pytest.raises(ValueError, match="metric must be one of"):
        evaluate([], [], metric="hausdorff")


def test_strict_thresholds_score_lower_than_maptr_ones():
    preds, gts = random_scene(5, num_samples=8)
    assert evaluate(preds, gts, thresholds="strict")["mAP"] < evaluate(preds, gts)["mAP"]
    assert evaluate(preds, gts, thresholds="long_range")["mAP"] >= evaluate(preds, gts)["mAP"]


def test_match_record_names_the_matched_gt():
    g = [gt([line(0, 0, 10, 0), line(0, 6, 10, 6)], [0, 0]), gt([line(0, 0, 10, 0)], [2])]
    p = [
        pred([line(0, 6.2, 10, 6.2), line(0, 30, 10, 30)], [0, 0], [0.9, 0.8]),
        pred([line(0, 0, 10, 0)], [2], [0.5]),
    ]
    m = evaluate(p, g, return_matches=True)["matches"]
    np.testing.assert_array_equal(m["gt_index"], [[1, -1, 2]] * 3)
