"""Argoverse 2 GT on hand-made lane graphs (map JSONs written here, read by the loader): StreamMapNet's three
divider clean-up steps, the full 3-D pose, and the same answer for moved and tilted copies of a map."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest
from kornia.geometry.conversions import axis_angle_to_rotation_matrix

from safemap_geo.data.map_gt import AV2_RULES, NUSCENES_RULES, map_instances
from safemap_geo.data.real.av2_map import load_av2_map

ROAD = [(-60.0, -7.0), (60.0, -7.0), (60.0, 7.0), (-60.0, 7.0)]  # a 14 m wide road along x


def _pose(x=0.0, y=0.0, z=0.0, yaw_deg=0.0, tilt_deg=(0.0, 0.0)) -> np.ndarray:
    """(4, 4) city_T_ego: yaw about z after a roll / pitch tilt (degrees)."""
    import torch

    roll, pitch = (math.radians(t) for t in tilt_deg)
    tilt = axis_angle_to_rotation_matrix(torch.tensor([[roll, pitch, 0.0]], dtype=torch.float64))[0].numpy()
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    T = np.eye(4)
    T[:3, :3] = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ tilt
    T[:3, 3] = [x, y, z]
    return T


def _pts(line, T=None) -> list[dict]:
    P = np.c_[np.asarray(line, dtype=np.float64), np.zeros(len(line)), np.ones(len(line))]
    if T is not None:
        P = P @ T.T
    return [{"x": float(p[0]), "y": float(p[1]), "z": float(p[2])} for p in P]


def _lane(i, left, right, left_mark="NONE", right_mark="NONE", T=None) -> dict:
    return {
        "id": i,
        "left_lane_boundary": _pts(left, T),
        "right_lane_boundary": _pts(right, T),
        "left_lane_mark_type": left_mark,
        "right_lane_mark_type": right_mark,
    }


def _write(tmp_path, lanes, drivable=(ROAD,), crossings=(), T=None):
    """A log folder whose map holds ``lanes`` (dicts of :func:`_lane`) and the drivable polygons, all moved by
    the city pose ``T`` (None: as given)."""
    data = {
        "lane_segments": {str(lane["id"]): lane for lane in lanes},
        "pedestrian_crossings": {
            str(k): {"id": k, "edge1": _pts(e1, T), "edge2": _pts(e2, T)}
            for k, (e1, e2) in enumerate(crossings)
        },
        "drivable_areas": {str(k): {"id": k, "area_boundary": _pts(a, T)} for k, a in enumerate(drivable)},
    }
    (tmp_path / "map").mkdir(parents=True, exist_ok=True)
    (tmp_path / "map" / "log_map_archive_x.json").write_text(json.dumps(data))
    return load_av2_map(tmp_path)


def _dividers(geometry, pose=None, rules=AV2_RULES):
    pts, labels = map_instances(geometry, np.eye(4) if pose is None else pose, rules=rules)
    return [p for p, k in zip(pts, labels) if k == 0]


def _same_lines(a, b, atol=1e-5):
    assert len(a) == len(b)
    for p, q in zip(a, b):
        assert p.shape == q.shape and np.abs(p - q).max() < atol


def _shared(T=None):
    """Two lanes of opposite directions sharing the painted centre line y = 0 (each stores it once)."""
    return [
        _lane(1, [(-60, 0), (60, 0)], [(-60, -3.5), (60, -3.5)], left_mark="DOUBLE_SOLID_YELLOW", T=T),
        _lane(2, [(60, 3.5), (-60, 3.5)], [(60, 0), (-60, 0)], right_mark="DOUBLE_SOLID_YELLOW", T=T),
    ]


def _on_edge(T=None):
    """A lane whose painted right boundary runs 0.1 m inside the road edge, and one 2 m inside (kept)."""
    return [
        _lane(1, [(-60, -3.5), (60, -3.5)], [(-60, -6.9), (60, -6.9)], right_mark="SOLID_WHITE", T=T),
        _lane(2, [(-60, 0), (60, 0)], [(-60, -5), (60, -5)], right_mark="SOLID_WHITE", T=T),
    ]


def _split(T=None):
    """One painted boundary y = 2 stored across three consecutive lane segments."""
    xs = [(-60, -10), (-10, 12), (12, 60)]
    return [
        _lane(i, [(a, 2), (b, 2)], [(a, -1.5), (b, -1.5)], left_mark="DASHED_WHITE", T=T)
        for i, (a, b) in enumerate(xs)
    ]


def test_two_lanes_sharing_a_boundary_give_one_divider(tmp_path):
    geometry = _write(tmp_path, _shared())
    assert len(geometry.dividers) == 2  # stored once per lane
    (div,) = _dividers(geometry)
    np.testing.assert_allclose(div, [[-30, 0], [30, 0]], atol=1e-5)
    assert len(_dividers(geometry, rules=NUSCENES_RULES)) == 2  # without the clean-up: twice


def test_a_divider_on_the_road_edge_is_removed(tmp_path):
    geometry = _write(tmp_path, _on_edge())
    (div,) = _dividers(geometry)
    np.testing.assert_allclose(div, [[-30, -5], [30, -5]], atol=1e-5)
    pts, labels = map_instances(geometry, np.eye(4), rules=AV2_RULES)
    assert (labels == 2).sum() == 2  # the road's two edges are boundaries


def test_a_boundary_split_across_three_segments_is_one_polyline(tmp_path):
    geometry = _write(tmp_path, _split())
    (div,) = _dividers(geometry)
    np.testing.assert_allclose(div, [[-30, 2], [-10, 2], [12, 2], [30, 2]], atol=1e-5)
    assert len(_dividers(geometry, rules=NUSCENES_RULES)) == 3


@pytest.mark.parametrize("graph", [_shared, _on_edge, _split])
@pytest.mark.parametrize(
    "pose",
    [
        _pose(1234.5, -876.25, 0.0, 37.0),
        _pose(-300.0, 4100.0, 12.5, -141.0, (2.3, -1.7)),  # tilted, as Argoverse 2 poses are
    ],
)
def test_moved_and_tilted_copies_give_the_same_result(tmp_path, graph, pose):
    here = _dividers(_write(tmp_path / "a", graph()))
    moved = _write(tmp_path / "b", graph(pose), drivable=(ROAD,), T=pose)
    _same_lines(_dividers(moved, pose), here)
    all_here = map_instances(_write(tmp_path / "a", graph()), np.eye(4), rules=AV2_RULES)
    all_moved = map_instances(moved, pose, rules=AV2_RULES)
    assert all_moved[1].tolist() == all_here[1].tolist()
    _same_lines(all_moved[0], all_here[0], atol=1e-4)


def test_the_full_pose_is_needed_for_a_tilted_map(tmp_path):
    pose = _pose(50.0, 20.0, 3.0, 10.0, (2.3, 0.0))  # rolled 2.3 degrees: y shrinks by 1 - cos, 4 mm at 5 m
    moved = _write(tmp_path, _on_edge(pose), T=pose)
    (div,) = _dividers(moved, pose)
    np.testing.assert_allclose(div, [[-30, -5], [30, -5]], atol=1e-5)
    (yaw_only,) = _dividers(moved, pose, rules=replace(AV2_RULES, full_pose=False))
    assert np.abs(yaw_only[:, 1] + 5.0).min() > 3e-3


def test_a_tilted_gt_point_projects_into_its_pixel(tmp_path):
    """A painted line on the (tilted) ground: its GT points, lifted to z = 0 in the ego frame, project through
    ego_T_cam and K onto the pixels of the map points themselves."""
    pose = _pose(500.0, -200.0, 30.0, 65.0, (1.5, -2.3))
    line = [(4.0, 2.5), (12.0, 2.0), (25.0, 1.0)]
    lanes = [_lane(1, line, [(x, y - 3.5) for x, y in line], left_mark="SOLID_WHITE", T=pose)]
    geometry = _write(tmp_path, lanes, T=pose)
    ego_T_cam = np.eye(4)  # a forward camera 1.6 m up, OpenCV axes (x right, y down, z forward)
    ego_T_cam[:3, :3] = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]
    ego_T_cam[:3, 3] = [1.5, 0.0, 1.6]
    K = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]])

    def pixels(points_ego: np.ndarray) -> np.ndarray:
        cam = (np.c_[points_ego, np.ones(len(points_ego))] @ np.linalg.inv(ego_T_cam).T)[:, :3]
        uv = cam @ K.T
        return uv[:, :2] / uv[:, 2:]

    city = np.array([[p["x"], p["y"], p["z"]] for p in lanes[0]["left_lane_boundary"]])
    want = pixels((np.c_[city, np.ones(3)] @ np.linalg.inv(pose).T)[:, :3])
    for rules, close in ((AV2_RULES, True), (NUSCENES_RULES, False)):
        (div,) = _dividers(geometry, pose, rules)
        got = pixels(np.c_[div.astype(np.float64), np.zeros(len(div))])
        err = np.abs(got - want).max()
        assert (err < 1e-3) if close else (err > 1.0), (rules, err)
