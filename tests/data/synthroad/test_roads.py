import numpy as np

from safemap_geo.data.synthroad.roads import (
    Road,
    curvature_profile,
    integrate_curvature,
    rigid_2d,
    straight_road,
)


def test_integrate_zero_curvature_is_straight():
    s = np.arange(0.0, 50.0, 1.0)
    xy, h = integrate_curvature(s, np.zeros_like(s), (1.0, 2.0), np.pi / 2)
    np.testing.assert_allclose(xy[:, 0], 1.0, atol=1e-9)
    np.testing.assert_allclose(xy[:, 1], 2.0 + s, atol=1e-9)
    np.testing.assert_allclose(h, np.pi / 2)


def test_integrate_constant_curvature_is_a_circle():
    radius = 40.0
    s = np.arange(0.0, 120.0, 0.5)
    xy, h = integrate_curvature(s, np.full_like(s, 1 / radius))
    centre = np.array([0.0, radius])  # turning left from the origin heading +x
    np.testing.assert_allclose(np.linalg.norm(xy - centre, axis=1), radius, atol=1e-3)
    np.testing.assert_allclose(h[-1], s[-1] / radius, atol=1e-9)


def test_curvature_profile_respects_straight_zone_and_radius():
    rng = np.random.default_rng(0)
    s = np.arange(0.0, 300.0, 1.0)
    k = curvature_profile(rng, s, min_radius=80.0, straight_zone=(100.0, 180.0), p_straight=0.0)
    assert np.all(k[(s >= 100) & (s <= 180)] == 0)
    assert np.abs(k).max() <= 1 / 80.0 + 1e-12
    assert np.abs(k).max() > 0


def test_straight_road_polygon_area_and_offsets():
    road = straight_road(np.zeros(2), 0.0, (-20.0, 20.0), 3.5, 2, 1)
    poly = road.polygon()
    assert poly.is_valid
    assert np.isclose(poly.area, 40.0 * 3 * 3.5, rtol=1e-6)
    np.testing.assert_allclose(road.offset(2.0)[:, 1], 2.0)
    c, h, wl, wr = road.at(20.0)
    np.testing.assert_allclose(c, [0.0, 0.0], atol=1e-9)
    assert (wl, wr) == (7.0, 3.5) and h == 0.0


def test_road_line_splits_where_mask_is_false():
    road = straight_road(np.zeros(2), 0.0, (0.0, 10.0), 3.0, 1, 1)
    where = np.ones(road.s.size, bool)
    where[4:6] = False
    lines = road.line(0.0, where)
    assert len(lines) == 2
    assert np.isclose(lines[0].length, 3.0) and np.isclose(lines[1].length, 4.0)


def test_rigid_2d_and_transformed():
    pts = np.array([[5.0, 5.0], [6.0, 5.0]])
    local = rigid_2d(pts, np.array([5.0, 5.0]), np.pi / 2)
    np.testing.assert_allclose(local, [[0.0, 0.0], [0.0, -1.0]], atol=1e-12)
    road = Road(pts, np.zeros(2), np.array([0.0, 1.0]), 3.0, np.ones(2), np.ones(2))
    moved = road.transformed(np.array([5.0, 5.0]), np.pi / 2)
    np.testing.assert_allclose(moved.heading, -np.pi / 2)


def test_curvature_profile_shape():
    s = np.arange(0.0, 10.0, 1.0)
    a = curvature_profile(np.random.default_rng(1), s)
    b = curvature_profile(np.random.default_rng(1), s)
    assert a.shape == s.shape
    np.testing.assert_array_equal(a, b)  # deterministic given the generator
