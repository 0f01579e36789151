"""Tests of safemap_geo.lit.wedge (AP split by the missing camera's wedge)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from safemap_geo.data.synthroad.sequence import pose_matrix
from safemap_geo.lit.benchmark import BenchmarkResult
from safemap_geo.lit.wedge import GROUPS, point_visibility, split_by_wedge, wedge_groups, wedge_scores


def _line(x0, x1, y):
    return np.array([[x0, y], [x1, y]], dtype=np.float64)


def test_point_visibility(rig_float64):
    vis = point_visibility(np.array([[10.0, 0.0], [-10.0, 0.0]]), rig_float64)
    front, back = rig_float64.index("CAM_FRONT"), rig_float64.index("CAM_BACK")
    assert vis.shape == (2, 6) and vis[0, front] and not vis[0, back] and vis[1, back] and not vis[1, front]


def test_wedge_groups_now_and_with_the_previous_frame(rig_float64):
    front = rig_float64.index("CAM_FRONT")
    ahead = _line(15.0, 25.0, 0.0)  # straight ahead: only the front camera sees it
    behind = _line(-25.0, -15.0, 0.0)
    assert wedge_groups([ahead, behind], rig_float64, front) == ["mostly-unseen", "outside"]
    # a line ahead and to the left, in the front camera and its left neighbour's overlap
    overlap = np.array([[15.0, 7.0], [15.0, 8.0]])
    assert point_visibility(overlap, rig_float64)[:, rig_float64.index("CAM_FRONT_LEFT")].all()
    assert wedge_groups([overlap], rig_float64, front) == ["mostly-covered"]
    # the ego drove 20 m forward: 0.5 s earlier the line 9 m ahead was 29 m ahead, again only in the front
    # camera
    pose = np.linalg.inv(pose_matrix(-20.0, 0.0, 0.0))
    near = _line(8.0, 10.0, 0.0)
    assert wedge_groups([near], rig_float64, front, pose, prev_available=[i != front for i in range(6)]) == [
        "mostly-unseen"
    ]
    # but when the front camera worked then (a per-frame failure) it saw it
    assert wedge_groups([near], rig_float64, front, pose, prev_available=[True] * 6) == ["mostly-covered"]
    assert wedge_groups([], rig_float64, front) == []
    with pytest.raises(ValueError, match="outside a rig"):
        wedge_groups([near], rig_float64, 7)


def test_split_and_scores(rig_float64):
    front = rig_float64.index("CAM_FRONT")
    gt = {"pts": [_line(15.0, 25.0, 0.0), _line(-25.0, -15.0, 0.0)], "labels": np.array([0, 0])}
    pred = {
        "pts": np.stack([_line(15.0, 25.0, 0.1), _line(-25.0, -15.0, 5.0)]),
        "labels": np.array([0, 0]),
        "scores": np.array([0.9, 0.8]),
    }
    split = split_by_wedge([pred], [gt], rig_float64, front)
    assert set(split) == set(GROUPS)
    assert len(split["mostly-unseen"][1][0]["pts"]) == 1 and len(split["outside"][0][0]["pts"]) == 1
    result = BenchmarkResult(
        predictions={"missing:CAM_FRONT": [pred], "full": [pred]}, ground_truths=[gt], keys=[0]
    )
    rows = wedge_scores(result, rig_float64)
    by = {r["group"]: r for r in rows}
    assert [r["condition"] for r in rows] == ["missing:CAM_FRONT"] * 3
    assert by["mostly-unseen"]["mAP"] > 0.3  # the close prediction matches (divider AP; other classes empty)
    assert by["outside"]["AP"]["divider"] == 0.0  # the prediction 5 m off misses
    assert by["mostly-covered"]["num_gt"] == 0 and by["mostly-covered"]["mAP"] is None
    result.prev_T_ego = [torch.eye(4).numpy()]
    assert len(wedge_scores(result, rig_float64)) == 3
