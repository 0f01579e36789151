"""The shared map-GT rules on hand-made maps with answers worked out by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest
from shapely import affinity
from shapely.geometry import LinearRing, LineString, Point, Polygon, box

from safemap_geo.data.map_gt import MapGeometry, map_instances, merge_parallel_crossings, pose_2d


def _pose(x: float = 0.0, y: float = 0.0, yaw_deg: float = 0.0) -> np.ndarray:
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:2, 3] = [x, y]
    return T


def _straight() -> MapGeometry:
    """A 10 m road along x, a centre divider and a lane divider from x = 10 on; a crossing stored in two
    halves."""
    return MapGeometry(
        dividers=[LineString([(-100, 0), (100, 0)]), LineString([(10, 2), (50, 2)])],
        crossings=[box(10, -5, 14, 0), box(10, 0, 14, 5)],
        drivable=[box(-100, -5, 0, 5), box(0, -5, 100, 5)],
    )


def _crossing() -> MapGeometry:
    """Two roads crossing at the origin (10 m wide), a zebra on the north arm."""
    return MapGeometry(
        dividers=[LineString([(-100, 0), (100, 0)])],
        crossings=[box(-5, 8, 5, 11)],
        drivable=[box(-100, -5, 100, 5), box(-5, -100, 5, 100)],
    )


def _ring() -> MapGeometry:
    """A ring road: an annulus of radii 6 and 12 around the origin."""
    return MapGeometry(
        dividers=[],
        crossings=[],
        drivable=[Point(0, 0).buffer(12.0, 256).difference(Point(0, 0).buffer(6.0, 256))],
    )


def _by_label(pts, labels, k):
    return [p for p, lab in zip(pts, labels) if lab == k]


def test_straight_road():
    pts, labels = map_instances(_straight(), _pose())
    div = _by_label(pts, labels, 0)
    np.testing.assert_allclose(div[0], [[-30, 0], [30, 0]], atol=1e-5)  # clipped to the window
    np.testing.assert_allclose(div[1], [[10, 2], [30, 2]], atol=1e-5)
    (cross,) = _by_label(pts, labels, 1)  # the two halves merged into one 4 x 10 m ring
    assert np.allclose(cross[0], cross[-1]) and len(cross) == 5 and LinearRing(cross).is_ccw
    assert Polygon(cross).area == pytest.approx(40.0)
    assert {tuple(v) for v in np.round(cross[:-1], 5)} == {(10, -5), (14, -5), (14, 5), (10, 5)}
    bnd = _by_label(pts, labels, 2)
    # the window's edges at x = +-30 are no boundary: the kerbs stop 0.2 m short; the exterior runs clockwise
    assert len(bnd) == 2
    top = next(b for b in bnd if b[0, 1] > 0)
    bottom = next(b for b in bnd if b[0, 1] < 0)
    np.testing.assert_allclose(top[[0, -1]], [[-29.8, 5], [29.8, 5]], atol=1e-5)
    np.testing.assert_allclose(bottom[[0, -1]], [[29.8, -5], [-29.8, -5]], atol=1e-5)
    assert all(p.dtype == np.float32 for p in pts) and labels.dtype == np.int64


def test_crossing_junction():
    pts, labels = map_instances(_crossing(), _pose())
    assert labels.tolist().count(0) == 1 and labels.tolist().count(1) == 1
    bnd = _by_label(pts, labels, 2)
    # the plus-shaped road inside the 60 x 30 window: four kerb corners, each an L from one window edge
    # (shrunk) to another, e.g. (29.8, 5) -> (5, 5) -> (5, 14.8); total length 4 * (24.8 + 9.8)
    assert len(bnd) == 4
    assert sum(LineString(b).length for b in bnd) == pytest.approx(4 * (24.8 + 9.8), abs=1e-4)
    corners = {tuple(np.round(b[1], 4)) for b in bnd}
    assert corners == {(5, 5), (-5, 5), (-5, -5), (5, -5)}


def test_ring_road():
    pts, labels = map_instances(_ring(), _pose())
    bnd = _by_label(pts, labels, 2)
    assert len(bnd) == 2 and labels.tolist() == [2, 2]
    radii = sorted(float(np.linalg.norm(b, axis=1).mean()) for b in bnd)
    assert radii == pytest.approx([6.0, 12.0], abs=1e-3)
    outer = max(bnd, key=lambda b: np.linalg.norm(b, axis=1).mean())
    inner = min(bnd, key=lambda b: np.linalg.norm(b, axis=1).mean())
    assert not LinearRing(outer).is_ccw and LinearRing(inner).is_ccw  # exterior clockwise, hole ccw
    assert LineString(outer).length == pytest.approx(2 * math.pi * 12, rel=1e-3)


@pytest.mark.parametrize("make", [_straight, _crossing, _ring])
def test_rotated_translated_copy_gives_the_same_ego_gt(make):
    ref_pts, ref_labels = map_instances(make(), _pose(3.0, -1.0, 10.0))
    yaw, tx, ty = 37.0, 512.0, -204.5

    def move(g):
        return affinity.translate(affinity.rotate(g, yaw, origin=(0, 0)), tx, ty)

    m = make()
    moved = MapGeometry(
        [move(g) for g in m.dividers], [move(g) for g in m.crossings], [move(g) for g in m.drivable]
    )
    c, s = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
    world_T_map = np.array([[c, -s, 0, tx], [s, c, 0, ty], [0, 0, 1, 0], [0, 0, 0, 1]])
    pts, labels = map_instances(moved, world_T_map @ _pose(3.0, -1.0, 10.0))
    assert labels.tolist() == ref_labels.tolist()
    for a, b in zip(pts, ref_pts):
        np.testing.assert_allclose(a, b, atol=1e-3)


def test_ego_pose_moves_the_gt():
    pts, _ = map_instances(_straight(), _pose(0.0, 1.0, 0.0))  # ego 1 m to the left: the road is 1 m right
    np.testing.assert_allclose(pts[0], [[-30, -1], [30, -1]], atol=1e-5)
    pts, labels = map_instances(_straight(), _pose(0.0, 0.0, 90.0))  # facing +y: the divider runs across
    np.testing.assert_allclose(pts[0][:, 0], [0, 0], atol=1e-5)
    np.testing.assert_allclose(sorted(pts[0][:, 1]), [-15, 15], atol=1e-5)


def test_non_parallel_crossings_stay_apart():
    a, b = box(0, 0, 10, 3), box(0, 0, 3, 10)  # an L of two perpendicular crossings
    assert len(merge_parallel_crossings([a, b])) == 2
    assert len(merge_parallel_crossings([a, box(9, 0, 19, 3)])) == 1


def test_bad_pose():
    with pytest.raises(ValueError, match="city_T_ego"):
        pose_2d(np.eye(2))
    with pytest.raises(ValueError, match="shrink"):
        map_instances(_straight(), _pose(), shrink=20.0)
