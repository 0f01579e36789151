import numpy as np
import pytest
import shapely
from shapely.geometry import LineString, MultiLineString, Polygon

from safemap_geo.data.synthroad.props import (
    choice_index,
    line_parts,
    place_facades,
    place_poles,
    place_vehicles,
    rect_quad,
    sample_appearance,
)
from safemap_geo.data.synthroad.roads import straight_road


def _same(a, b) -> bool:
    fa, fb = dict(vars(a)), dict(vars(b))
    pa, pb = fa.pop("patches"), fb.pop("patches")
    return fa == fb and len(pa) == len(pb) and all(np.array_equal(p, q) for p, q in zip(pa, pb))


@pytest.fixture(scope="module")
def road():
    r = straight_road(np.zeros(2), 0.0, (-100.0, 100.0), 3.5, 2, 2)
    return r, r.polygon()


def test_rect_quad_is_counter_clockwise_and_sized():
    q = rect_quad(np.zeros(2), np.array([1.0, 0.0]), np.array([0.0, 1.0]), (-2.0, 2.0), (-1.0, 1.0))
    poly = Polygon(q)
    assert np.isclose(poly.area, 8.0) and poly.exterior.is_ccw


def test_choice_index_follows_probabilities():
    rng = np.random.default_rng(0)
    draws = np.array([choice_index(rng, (1.0, 3.0)) for _ in range(2000)])
    assert set(draws.tolist()) == {0, 1} and abs(draws.mean() - 0.75) < 0.04


def test_line_parts():
    assert len(line_parts(MultiLineString([[(0, 0), (1, 0)], [(2, 0), (3, 0)]]))) == 2
    assert len(line_parts(LineString([(0, 0), (1, 1)]))) == 1
    assert line_parts(LineString()) == []


def test_vehicles_poles_facades_are_placed_sensibly(road):
    r, area = road
    rng = np.random.default_rng(3)
    cars = place_vehicles(rng, [r], area, rate=6.0)
    assert cars and all(area.buffer(0.5).contains(Polygon(v.footprint)) for v in cars)
    poles = place_poles(np.random.default_rng(1), r, area, sidewalk=3.0)
    assert all(not area.contains(shapely.Point(p.footprint.mean(axis=0))) for p in poles)
    walls = place_facades(np.random.default_rng(2), area, sidewalk=3.0)
    for w in walls:
        assert w.height > 0 and all(z0 < z1 <= w.height for z0, z1 in w.bands)
        assert LineString(w.pts).distance(area) > 3.0  # beyond the sidewalk
    assert place_vehicles(np.random.default_rng(0), [r], area, rate=0.0) == []


def test_sample_appearance_is_deterministic(road):
    _, area = road
    a = sample_appearance(np.random.default_rng(9), area)
    b = sample_appearance(np.random.default_rng(9), area)
    assert _same(a, b) and not _same(a, sample_appearance(np.random.default_rng(10), area))
    assert all(0 <= c <= 255 for c in (*a.asphalt, *a.sidewalk, *a.grass, *a.sky_horizon, *a.sky_zenith))
    assert all(area.contains(Polygon(p)) for p in a.patches)
