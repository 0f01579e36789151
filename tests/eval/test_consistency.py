"""C-mAP, the post-hoc tracker and map-range clipping."""

from __future__ import annotations

import numpy as np
import pytest
from vector_scenes import line

from safemap_geo.eval.chamfer_ap import evaluate
from safemap_geo.eval.consistency import consistent_true_positives, evaluate_cmap
from safemap_geo.eval.thresholds import LONG_RANGE
from safemap_geo.eval.tracker import track_sequence, warp_points
from safemap_geo.eval.window import clip_polyline, clip_samples


def frame(pts, labels, scores, ids):
    return {"pts": list(pts), "labels": list(labels), "scores": list(scores), "ids": list(ids)}


def gt_frame(pts, labels, ids):
    return {"pts": list(pts), "labels": list(labels), "ids": list(ids)}


def test_consistency_rule_by_hand():
    """GT 7 matched by track 0, then track 1, then track 0 again: the second TP becomes a FP."""
    tp = np.array([[True, True, True, False]])
    gt_index = np.array([[0, 1, 2, -1]])
    labels = np.zeros(4, dtype=int)
    pred_ids = np.array([0, 1, 0, 5])
    gt_ids = np.array([7, 7, 7])
    same = np.zeros(4, dtype=int)
    np.testing.assert_array_equal(
        consistent_true_positives(tp, gt_index, labels, pred_ids, gt_ids, same), [[True, False, True, False]]
    )
    # in another sequence the GT id is another instance: nothing changes
    np.testing.assert_array_equal(
        consistent_true_positives(tp, gt_index, labels, pred_ids, gt_ids, np.array([0, 1, 2, 3])), tp
    )


def test_cmap_counts_a_track_switch_as_false_positive():
    g = [gt_frame([line(0, 0, 10, 0)], [0], [3]) for _ in range(3)]
    steady = [frame([line(0, 0.1, 10, 0.1)], [0], [0.9], [1]) for _ in range(3)]
    switch = [frame([line(0, 0.1, 10, 0.1)], [0], [0.9], [k]) for k in (1, 2, 1)]
    seq = [0, 0, 0]
    assert evaluate_cmap(steady, g, seq)["mAP"] == pytest.approx(1.0)
    r = evaluate_cmap(switch, g, seq)
    assert r["mAP_same_predictions"] == pytest.approx(1.0)
    # ranked TP, FP, TP (equal scores: input order): precision 1, 1/2, 2/3 at recall 1/3, 1/3, 2/3
    assert r["AP"]["divider"] == pytest.approx(1 / 3 + (2 / 3) * (1 / 3))
    assert r["mAP"] < r["mAP_same_predictions"]


def test_cmap_leaves_low_scores_out_and_needs_ids():
    g = [gt_frame([line(0, 0, 10, 0)], [0], [3])]
    low = [frame([line(0, 0, 10, 0)], [0], [0.3], [1])]
    assert evaluate_cmap(low, g, [0])["mAP"] == 0.0
    with pytest.raises(ValueError, match="needs 'ids'"):
        evaluate_cmap([{"pts": [], "labels": [], "scores": []}], g, [0])


def test_tracker_follows_elements_through_ego_motion():
    """The ego moves 2 m left per frame (a lane change): static lines move 2 m right in each new frame."""
    step = np.eye(4)
    step[1, 3] = 2.0  # frame f's ego -> frame f-1's ego: a point at y in f is at y + 2 in f-1
    frames = [
        frame(
            [line(0, 3 - 2 * f, 20, 3 - 2 * f), line(0, -3 - 2 * f, 20, -3 - 2 * f)],
            [0, 2],
            [0.9, 0.8],
            [0, 0],
        )
        for f in range(4)
    ]
    ids = track_sequence(frames, [np.eye(4)] + [step] * 3)
    assert all(np.array_equal(i, ids[0]) for i in ids)
    assert len(set(ids[0].tolist())) == 2
    # without the ego motion the 2 m shift per frame exceeds the gate: new tracks every frame
    ids = track_sequence(frames, [np.eye(4)] * 4, max_distance=1.0)
    assert len({int(i) for f in ids for i in f}) == 8
    np.testing.assert_allclose(warp_points(np.array([[1.0, 2.0]]), step), [[1.0, 4.0]])


def test_tracker_does_not_link_across_classes_or_low_scores():
    a = frame([line(0, 0, 10, 0)], [0], [0.9], [0])
    b = frame([line(0, 0, 10, 0)], [1], [0.9], [0])
    c = frame([line(0, 0, 10, 0)], [0], [0.1], [0])
    ids = track_sequence([a, b, c], [np.eye(4)] * 3)
    assert len({int(f[0]) for f in ids}) == 3


def test_clip_polyline_and_samples():
    window = ((-30.0, 30.0), (-15.0, 15.0))
    inside = np.array([[0.0, 0.0], [10.0, 1.0]])
    assert clip_polyline(inside, window)[0] is not None
    np.testing.assert_array_equal(clip_polyline(inside, window)[0], inside)
    # leaves and re-enters the window: two pieces
    zigzag = np.array([[0.0, 0.0], [0.0, 20.0], [5.0, 20.0], [5.0, 0.0]])
    pieces = clip_polyline(zigzag, window)
    assert len(pieces) == 2 and all(np.abs(p[:, 1]).max() <= 15.0 for p in pieces)
    # a closed outline is clipped as a polygon: closed again, inside the window
    square = np.array([[25.0, 0.0], [35.0, 0.0], [35.0, 5.0], [25.0, 5.0], [25.0, 0.0]])
    (ring,) = clip_polyline(square, window)
    assert (ring[0] == ring[-1]).all() and ring[:, 0].max() == pytest.approx(30.0)
    sample = {
        "pts": [zigzag, inside, np.array([[40.0, 0], [50.0, 0]])],
        "labels": [0, 2, 1],
        "scores": [0.9, 0.5, 0.1],
    }
    (out,) = clip_samples([sample], window)
    assert out["labels"].tolist() == [0, 0, 2] and out["scores"].tolist() == [0.9, 0.9, 0.5]
    with pytest.raises(ValueError, match="min < max"):
        clip_samples([sample], ((1, 0), (0, 1)))


def test_the_long_range_keeps_what_the_maptr_window_cuts():
    g = [{"pts": [np.array([[-45.0, 0.0], [45.0, 0.0]])], "labels": [0]}]
    p = [{"pts": [np.array([[-45.0, 0.2], [45.0, 0.2]])], "labels": [0], "scores": [0.9]}]
    near = ((-30.0, 30.0), (-15.0, 15.0))
    assert evaluate(clip_samples(p, near), clip_samples(g, near))["mAP"] == pytest.approx(1.0)
    half = [{"pts": [np.array([[-45.0, 0.2], [0.0, 0.2]])], "labels": [0], "scores": [0.9]}]
    assert evaluate(clip_samples(half, LONG_RANGE), clip_samples(g, LONG_RANGE))["mAP"] == 0.0
