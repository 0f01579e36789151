"""Chamfer AP: resampling, hand-worked protocol cases, validation, decoding and property tests."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.distance import cdist
from vector_scenes import gt, line, pred, random_scene

from safemap_geo.eval.chamfer_ap import (
    average_precision,
    decode_predictions,
    evaluate,
    resample_polylines,
    score_matrix,
)

CLASSES = ("divider", "ped_crossing", "boundary")
PROPERTY = settings(max_examples=30, deadline=None)


def reference_evaluate(predictions, ground_truth, thresholds=(0.5, 1.0, 1.5)):
    """MapTR's protocol written out per pair and per point (shapely interpolate, one cdist per pair)."""

    def resample(p):
        ls = shapely.LineString(p)
        return np.array([ls.interpolate(d).coords[0] for d in np.linspace(0, ls.length, 100)])

    def buffer(p):
        return shapely.LineString(p).buffer(2.0, cap_style="flat", join_style="mitre")

    out = {}
    for c, name in enumerate(CLASSES):
        tps, scores, num_gts = {t: [] for t in thresholds}, [], 0
        for pr, g in zip(predictions, ground_truth):
            keep = [k for k in range(len(pr["pts"])) if pr["labels"][k] == c and len(pr["pts"][k]) >= 2]
            pl = [resample(pr["pts"][k]) for k in keep]
            sc = np.array([pr["scores"][k] for k in keep], dtype=float)
            gl = [resample(p) for p, lab in zip(g["pts"], g["labels"]) if lab == c]
            num_gts += len(gl)
            m = np.full((len(pl), len(gl)), -100.0)
            for i, a in enumerate(pl):
                for j, b in enumerate(gl):
                    if buffer(a).intersects(buffer(b)):
                        d = cdist(a, b)
                        m[i, j] = -(d.min(1).mean() + d.min(0).mean()) / 2
            for t in thresholds:
                tp = np.zeros(len(pl), dtype=bool)
                if gl:
                    taken = np.zeros(len(gl), dtype=bool)
                    for i in np.argsort(-sc, kind="stable"):
                        j = int(m[i].argmax())
                        if m[i, j] >= -t and not taken[j]:
                            taken[j] = tp[i] = True
                tps[t].append(tp)
            scores.append(sc)
        order = np.argsort(-np.concatenate(scores), kind="stable")
        out[name] = {}
        for t in thresholds:
            tp = np.concatenate(tps[t])[order]
            ctp, cfp = np.cumsum(tp), np.cumsum(~tp)
            eps = np.finfo(np.float32).eps
            out[name][t] = average_precision(ctp / max(num_gts, eps), ctp / np.maximum(ctp + cfp, eps))
    return out


# ------------------------------------------------------------------------------------------------ resampling


def test_resample_matches_shapely_interpolate():
    rng = np.random.default_rng(0)
    lines = []
    for _ in range(200):
        p = rng.normal(size=(int(rng.integers(2, 30)), 2)) * rng.choice([0.01, 1.0, 30.0])
        if rng.random() < 0.4:  # duplicate vertices (zero-length segments)
            p = np.repeat(p, 2, axis=0)
        lines.append(p)
    lines.append(np.ones((5, 2)))  # zero length
    out = resample_polylines(lines)
    assert out.shape == (len(lines), 100, 2)
    for p, o in zip(lines, out):
        ls = shapely.LineString(p)
        ref = np.array([ls.interpolate(d).coords[0] for d in np.linspace(0, ls.length, 100)])
        np.testing.assert_allclose(o, ref, rtol=0, atol=1e-9)


def test_resample_is_even_by_arc_length():
    out = resample_polylines([np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 4.0]])], num_points=8)[0]
    steps = np.linalg.norm(np.diff(out, axis=0), axis=1)
    assert out[0].tolist() == [0.0, 0.0] and out[-1].tolist() == [3.0, 4.0]
    # points 1 apart along the path; the step across the corner is a chord, shorter than 1
    np.testing.assert_allclose(np.sort(steps)[1:], 1.0)


def test_resample_rejects_bad_shapes():
    with pytest.raises(ValueError, match="polyline 1"):
        resample_polylines([line(0, 0, 1, 1), np.zeros((1, 2))])


# ------------------------------------------------------------------------------------------ basic outcomes


def test_perfect_predictions_give_one():
    preds, gts = random_scene(1, num_samples=6)
    perfect = [pred(g["pts"], g["labels"], np.linspace(1, 0.5, len(g["labels"]))) for g in gts]
    res = evaluate(perfect, gts)
    present = [n for n in CLASSES if res["num_gts"][n] > 0]
    assert present and res["mAP"] == 1.0
    assert all(res["AP"][n] == 1.0 for n in present)


def test_no_predictions_give_zero():
    _, gts = random_scene(2, num_samples=4)
    empty = [pred([], [], []) for _ in gts]
    res = evaluate(empty, gts)
    assert res["mAP"] == 0.0
    assert all(v == 0.0 for v in res["AP"].values())
    assert sum(res["num_preds"].values()) == 0


def test_no_ground_truth_anywhere_gives_zero_map():
    res = evaluate([pred([line(0, 0, 5, 0)], [0], [0.9])], [gt([], [])])
    assert res["mAP"] == 0.0 and res["num_gts"] == {n: 0 for n in CLASSES}


def test_sample_order_does_not_matter():
    preds, gts = random_scene(3, num_samples=8)
    perm = np.random.default_rng(0).permutation(len(preds))
    a = evaluate(preds, gts)
    b = evaluate([preds[i] for i in perm], [gts[i] for i in perm])
    assert a == b


def test_result_layout():
    preds, gts = random_scene(4)
    res = evaluate(preds, gts, thresholds=(0.5, 1.5))
    assert set(res) >= {"mAP", "AP", "AP_thr", "mAP_thr", "recall", "num_gts", "num_preds"}
    assert res["thresholds"] == [0.5, 1.5] and res["class_names"] == list(CLASSES)
    for n in CLASSES:
        assert set(res["AP_thr"][n]) == {0.5, 1.5}
        assert res["AP"][n] == pytest.approx(np.mean(list(res["AP_thr"][n].values())))
    assert res["num_gts"]["divider"] == sum(int(np.sum(np.asarray(g["labels"]) == 0)) for g in gts)


# ------------------------------------------------------------------------------------- hand-worked cases


@pytest.mark.parametrize(
    ("shift", "expected"),
    [
        (0.3, {0.5: 1.0, 1.0: 1.0, 1.5: 1.0}),
        (0.5, {0.5: 1.0, 1.0: 1.0, 1.5: 1.0}),
        (0.75, {0.5: 0.0, 1.0: 1.0, 1.5: 1.0}),
        (1.25, {0.5: 0.0, 1.0: 0.0, 1.5: 1.0}),
        (1.75, {0.5: 0.0, 1.0: 0.0, 1.5: 0.0}),
    ],
)
def test_shifted_line_at_each_threshold(shift, expected):
    g = line(0, 0, 10, 0)
    p = g + [0.0, shift]
    assert score_matrix([p], [g])[0, 0] == pytest.approx(-shift, abs=1e-12)
    res = evaluate([pred([p], [0], [0.9])], [gt([g], [0])])
    assert res["AP_thr"]["divider"] == expected  # a score of exactly -threshold matches (>=)
    assert res["AP"]["divider"] == pytest.approx(np.mean(list(expected.values())))
    assert res["mAP"] == res["AP"]["divider"]  # the only class with GT


def test_two_predictions_compete_for_one_gt_no_second_choice():
    g1, g2 = line(0, 0, 10, 0), line(0, 1.2, 10, 1.2)
    a, b = g1 + [0, 0.1], g1 + [0, 0.3]  # both closest to g1; b is within 0.9 m of the free g2
    m = score_matrix([a, b], [g1, g2])
    np.testing.assert_allclose(m, [[-0.1, -1.1], [-0.3, -0.9]], atol=1e-12)
    res = evaluate([pred([b, a], [0, 0], [0.8, 0.9])], [gt([g1, g2], [0, 0])])
    # a (0.9) takes g1; b's best is g1, taken -> FP even though g2 is free: recall 1/2, precision 1 then 1/2
    assert res["AP_thr"]["divider"][1.0] == pytest.approx(0.5)
    assert res["recall"]["divider"][1.0] == pytest.approx(0.5)


def test_higher_score_wins_even_if_worse_fit():
    g = line(0, 0, 10, 0)
    good, poor = g + [0, 0.05], g + [0, 0.4]
    res = evaluate([pred([good, poor], [0, 0], [0.2, 0.9])], [gt([g], [0])])
    # poor (0.9) comes first and takes the GT at 0.5 m; good is then a FP: precision 1 at recall 1
    assert res["AP_thr"]["divider"][0.5] == 1.0
    res = evaluate([pred([good, poor], [0, 0], [0.2, 0.9])], [gt([g], [0])], thresholds=(0.3,))
    # at 0.3 m poor cannot match: FP first, then good TP -> precision 1/2 at recall 1
    assert res["AP"]["divider"] == pytest.approx(0.5)


@pytest.mark.parametrize("gate", ["fast", "geos"])
def test_buffer_gating(gate):
    g = line(0, 0, 1, 0)
    apart = line(1.1, 0, 2.1, 0)  # Chamfer 0.6 m, but flat-capped buffers end at x = 1 and x = 1.1
    overlapping = line(0.9, 0, 1.9, 0)  # Chamfer ~0.41 m and the buffers overlap
    assert score_matrix([apart], [g])[0, 0] == -100.0
    assert score_matrix([overlapping], [g])[0, 0] == pytest.approx(-0.4056, abs=1e-4)
    res = evaluate([pred([apart], [0], [0.9])], [gt([g], [0])], gate=gate)
    assert res["mAP"] == 0.0
    res = evaluate([pred([overlapping], [0], [0.9])], [gt([g], [0])], gate=gate)
    assert res["AP_thr"]["divider"] == {0.5: 1.0, 1.0: 1.0, 1.5: 1.0}


def test_buffer_gating_side_by_side_lines():
    g = line(0, 0, 10, 0)
    # parallel lines 1.2 m apart: buffers overlap; Chamfer 1.2 matches at 1.5 only
    res = evaluate([pred([g + [0, 1.2]], [0], [0.9])], [gt([g], [0])])
    assert res["AP_thr"]["divider"] == {0.5: 0.0, 1.0: 0.0, 1.5: 1.0}


def test_class_separation():
    g = line(0, 0, 10, 0)
    res = evaluate([pred([g], [0], [0.9])], [gt([g], [2])])
    assert res["AP"] == {"divider": 0.0, "ped_crossing": 0.0, "boundary": 0.0}
    assert res["num_gts"]["boundary"] == 1 and res["num_preds"]["divider"] == 1
    assert res["mAP"] == 0.0  # only boundary has GT, and nothing predicted it


def test_empty_sample_predictions_are_false_positives():
    g = line(0, 0, 10, 0)
    preds = [pred([g], [0], [0.5]), pred([g + [0, 3]], [0], [0.99])]
    gts = [gt([g], [0]), gt([], [])]
    res = evaluate(preds, gts)
    # pooled: FP (0.99, no GT in its sample) then TP -> precision 1/2 at recall 1
    assert res["AP"]["divider"] == pytest.approx(0.5)
    res = evaluate([pred([], [], []), pred([g], [0], [0.5])], [gt([g], [0]), gt([g], [0])])
    assert res["AP"]["divider"] == pytest.approx(0.5)  # a sample without predictions: its GT is missed


def test_degenerate_lines():
    g = line(0, 0, 10, 0)
    point = np.array([[5.0, 0.0]])  # < 2 points: dropped
    dot = np.array([[5.0, 0.0], [5.0, 0.0], [5.0, 0.0]])  # zero length: never matches
    res = evaluate([pred([point, g], [0, 0], [0.99, 0.5])], [gt([g], [0])])
    assert res["num_preds"]["divider"] == 1 and res["AP"]["divider"] == 1.0
    res = evaluate([pred([dot, g], [0, 0], [0.99, 0.5])], [gt([g], [0])])
    assert res["num_preds"]["divider"] == 2 and res["AP"]["divider"] == pytest.approx(0.5)
    res = evaluate([pred([dot], [0], [0.9])], [gt([dot], [0])])  # zero-length GT counts but never matches
    assert res["num_gts"]["divider"] == 1 and res["AP"]["divider"] == 0.0


def test_closed_ped_crossing_either_direction():
    ring = np.array([[0, 0], [4, 0], [4, 10], [0, 10], [0, 0]], dtype=float)
    res = evaluate([pred([ring[::-1] + 0.1], [1], [0.9])], [gt([ring], [1])])
    assert res["AP"]["ped_crossing"] == 1.0 and res["mAP"] == 1.0


def test_pts_as_one_array_and_numpy_types():
    g = np.stack([line(0, 0, 10, 0), line(0, 5, 10, 5)])
    res = evaluate(
        [{"pts": g + 0.1, "labels": np.array([0, 2]), "scores": np.array([0.9, 0.8])}],
        [{"pts": g, "labels": np.array([0, 2])}],
    )
    assert res["mAP"] == 1.0


def test_average_precision_voc_area():
    assert average_precision(np.array([0.5, 0.5, 1.0]), np.array([1.0, 0.5, 2 / 3])) == pytest.approx(
        0.5 * 1.0 + 0.5 * 2 / 3
    )
    assert average_precision(np.array([]), np.array([])) == 0.0


# ------------------------------------------------------------------------------------------------ errors


@pytest.mark.parametrize(
    ("bad", "match"),
    [
        ({"pts": [line(0, 0, 1, 1)], "labels": [0]}, r"predictions\[1\].*missing key.*scores"),
        ({"pts": [[[0, 0], [1]]], "labels": [0], "scores": [0.5]}, r"predictions\[1\].*instance 0.*ragged"),
        ({"pts": [[[0, 0], [np.nan, 1]]], "labels": [0], "scores": [0.5]}, r"predictions\[1\].*non-finite"),
        ({"pts": [line(0, 0, 1, 1)], "labels": [7], "scores": [0.5]}, r"predictions\[1\].*unknown label 7"),
        ({"pts": [line(0, 0, 1, 1)], "labels": [0.5], "scores": [0.5]}, r"predictions\[1\].*not an integer"),
        ({"pts": [line(0, 0, 1, 1)], "labels": [0, 1], "scores": [0.5]}, r"predictions\[1\].*2 entries"),
        (
            {"pts": [line(0, 0, 1, 1)], "labels": [0], "scores": [float("inf")]},
            r"predictions\[1\].*not finite",
        ),
        ({"pts": [np.zeros((3, 3))], "labels": [0], "scores": [0.5]}, r"predictions\[1\].*\(3, 3\)"),
        ({"pts": "abc", "labels": [0], "scores": [0.5]}, r"predictions\[1\].*sequence"),
    ],
)
def test_malformed_predictions_name_the_sample(bad, match):
    good = pred([line(0, 0, 1, 1)], [0], [0.9])
    with pytest.raises(ValueError, match=match):
        evaluate([good, {"token": "t1", **bad}], [gt([], []), gt([], [])])


def test_malformed_ground_truth_names_the_sample():
    with pytest.raises(ValueError, match=r"ground_truth\[0\].*instance 1.*1 point"):
        evaluate([pred([], [], [])], [gt([line(0, 0, 1, 1), np.zeros((1, 2))], [0, 0])])
    with pytest.raises(ValueError, match=r"ground_truth\[0\].*unknown label -1"):
        evaluate([pred([], [], [])], [gt([line(0, 0, 1, 1)], [-1])])
    with pytest.raises(ValueError, match="1 prediction samples but 2"):
        evaluate([pred([], [], [])], [gt([], []), gt([], [])])


def test_bad_thresholds_and_gate():
    with pytest.raises(ValueError, match="thresholds"):
        evaluate([], [], thresholds=(0.5, 100.0))
    with pytest.raises(ValueError, match="thresholds"):
        evaluate([], [], thresholds=())
    with pytest.raises(ValueError, match="gate"):
        evaluate([], [], gate="nope")


# ---------------------------------------------------------------------------------------------- decoding


class FakeTensor:
    """Quacks like a CPU torch tensor: detach(), cpu() and __array__."""

    def __init__(self, a):
        self.a = np.asarray(a, dtype=np.float32)

    def detach(self):
        return self

    def cpu(self):
        return self

    def __array__(self, dtype=None, copy=None):
        return self.a if dtype is None else self.a.astype(dtype)


def test_decode_predictions_topk_and_labels():
    rng = np.random.default_rng(0)
    q, c, p = 7, 3, 5
    logits, points = rng.normal(size=(q, c)), rng.normal(size=(q, p, 2))
    out = decode_predictions(logits, points, k=4)
    assert isinstance(out, list) and len(out) == 1
    d = out[0]
    flat = 1 / (1 + np.exp(-logits.ravel()))
    top = np.argsort(-flat)[:4]
    np.testing.assert_allclose(d["scores"], flat[top])
    np.testing.assert_array_equal(d["labels"], top % c)
    np.testing.assert_array_equal(d["query"], top // c)
    np.testing.assert_array_equal(d["pts"], points[top // c])
    assert d["pts"].shape == (4, p, 2) and np.all(np.diff(d["scores"]) <= 0)


def test_decode_predictions_batched_tensor_like_and_clamped_k():
    rng = np.random.default_rng(1)
    logits, points = FakeTensor(rng.normal(size=(2, 4, 3))), FakeTensor(rng.normal(size=(2, 4, 6, 2)))
    out = decode_predictions(logits, points, k=50)
    assert len(out) == 2 and all(len(d["scores"]) == 12 for d in out)
    res = evaluate(out, [gt([], []), gt([], [])])  # evaluate() takes the decoded format as it is
    assert res["num_preds"] == {n: 8 for n in CLASSES}


def test_decode_predictions_shape_errors():
    with pytest.raises(ValueError, match="logits"):
        decode_predictions(np.zeros((4, 3)), np.zeros((5, 6, 2)))
    with pytest.raises(ValueError, match="k must"):
        decode_predictions(np.zeros((4, 3)), np.zeros((4, 6, 2)), k=0)


# ------------------------------------------------------------------------------------------------ properties


@PROPERTY
@given(seed=st.integers(0, 2**32 - 1))
def test_matches_per_pair_reference(seed):
    preds, gts = random_scene(seed)
    res = evaluate(preds, gts)
    ref = reference_evaluate(preds, gts)
    for n in CLASSES:
        for t in (0.5, 1.0, 1.5):
            assert res["AP_thr"][n][t] == pytest.approx(ref[n][t], abs=1e-12)


@PROPERTY
@given(seed=st.integers(0, 2**32 - 1), data=st.data())
def test_permuting_predictions_within_a_sample(seed, data):
    preds, gts = random_scene(seed)
    shuffled = []
    for p in preds:
        perm = data.draw(st.permutations(range(len(p["labels"]))))
        shuffled.append({k: [p[k][i] for i in perm] for k in ("pts", "labels", "scores")})
    assert evaluate(shuffled, gts) == evaluate(preds, gts)


@PROPERTY
@given(seed=st.integers(0, 2**32 - 1), dx=st.floats(-50, 50), dy=st.floats(-50, 50))
def test_translation_invariance(seed, dx, dy):
    preds, gts = random_scene(seed)
    move = np.array([dx, dy])
    moved_p = [{**p, "pts": [np.asarray(x) + move for x in p["pts"]]} for p in preds]
    moved_g = [{**g, "pts": [np.asarray(x) + move for x in g["pts"]]} for g in gts]
    a, b = evaluate(preds, gts), evaluate(moved_p, moved_g)
    for n in CLASSES:
        for t in (0.5, 1.0, 1.5):
            assert a["AP_thr"][n][t] == pytest.approx(b["AP_thr"][n][t], abs=1e-9)


@PROPERTY
@given(seed=st.integers(0, 2**32 - 1))
def test_ap_bounds_and_gates_agree(seed):
    preds, gts = random_scene(seed, num_samples=4)
    fast, geos = evaluate(preds, gts, gate="fast"), evaluate(preds, gts, gate="geos")
    assert fast == geos
    assert 0.0 <= fast["mAP"] <= 1.0
    for n in CLASSES:
        assert all(0.0 <= v <= 1.0 for v in fast["AP_thr"][n].values())
        if fast["num_gts"][n] == 0:
            assert fast["AP"][n] == 0.0


def _curly_line(rng, kind):
    v = int(rng.integers(2, 25))
    if kind == "hairpin":
        t = np.linspace(0, np.pi * rng.uniform(0.5, 2.5), v)
        pts = rng.uniform(0.1, 6) * np.stack([np.cos(t), np.sin(t)], axis=1)
    elif kind == "spiral":
        t = np.linspace(0, rng.uniform(2, 6) * np.pi, max(v, 10))
        pts = np.linspace(rng.uniform(0.1, 2), rng.uniform(2, 8), len(t))[:, None] * np.stack(
            [np.cos(t), np.sin(t)], axis=1
        )
    elif kind == "zigzag":
        pts = np.stack(
            [np.arange(v) * rng.uniform(0.05, 2), (np.arange(v) % 2) * rng.uniform(0.1, 4)], axis=1
        )
    elif kind == "ring":
        w, h = rng.uniform(0.5, 8, 2)
        pts = np.array([[0, 0], [w, 0], [w, h], [0, h], [0, 0]], dtype=float)
    else:  # noisy or self-crossing
        pts = (
            rng.uniform(-5, 5, size=(v, 2))
            if kind == "cross"
            else np.cumsum(rng.normal(0, 1, (v, 2)), axis=0)
        )
    return pts + rng.normal(0, 0.05, size=pts.shape)


def test_fast_gate_never_contradicts_geos():
    from safemap_geo.eval.gating import (
        buffers_intersect,
        certainly_overlapping,
        chamfer_block,
        far_from_ends,
    )

    rng = np.random.default_rng(7)
    kinds = ("hairpin", "spiral", "zigzag", "ring", "cross", "noisy")
    a_lines, b_lines = [], []
    for i in range(600):
        a = _curly_line(rng, kinds[i % len(kinds)])
        b = _curly_line(rng, kinds[(i // 6) % len(kinds)]) if i % 3 == 0 else a + rng.normal(0, 1.0, size=2)
        a_lines.append(a)
        b_lines.append(b + rng.uniform(-3, 3, size=2))
    a, b = resample_polylines(a_lines), resample_polylines(b_lines)
    ax, ay, bx, by = a[..., 0], a[..., 1], b[..., 0], b[..., 1]
    _, near_a, near_b = chamfer_block(ax, ay, bx, by)
    certain = certainly_overlapping(
        near_a, near_b, far_from_ends(ax, ay, 2.5), far_from_ends(bx, by, 2.5), 2.0
    )
    idx = np.arange(len(a))
    geos = buffers_intersect((ax, ay), (bx, by), idx, idx, 2.0)
    assert certain.sum() > 100  # the test exercises the shortcut
    assert not np.any(certain & ~geos)


def test_decode_then_evaluate_perfect_model():
    g = np.stack([line(0, 0, 10, 0), line(0, 4, 10, 4), line(-3, -3, -3, 9)])
    labels = np.array([0, 2, 1])
    logits = np.full((5, 3), -8.0)
    logits[np.arange(3), labels] = 6.0  # queries 3 and 4 are background
    points = np.concatenate([resample_polylines(g, 20), np.zeros((2, 20, 2))])
    res = evaluate(decode_predictions(logits, points, k=5), [gt(list(g), labels)])
    # the two background detections rank last (ties: lowest flat index), so they cost no AP
    assert res["mAP"] == 1.0 and sum(res["num_preds"].values()) == 5
