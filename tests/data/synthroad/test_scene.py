import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon

from safemap_geo.data.synthroad.scene import SceneConfig, generate_scene


def _signature(scene):
    return (
        [d.pts.round(6).tobytes() for d in scene.dividers],
        [c.round(6).tobytes() for c in scene.crossings],
        round(scene.road_area.area, 6),
    )


def _same_appearance(a, b) -> bool:
    fa, fb = dict(vars(a)), dict(vars(b))
    pa, pb = fa.pop("patches"), fb.pop("patches")
    return fa == fb and len(pa) == len(pb) and all(np.array_equal(p, q) for p, q in zip(pa, pb))


def test_generate_scene_is_deterministic():
    a, b = generate_scene(123), generate_scene(123)
    assert _signature(a) == _signature(b)
    assert [v.footprint.tobytes() for v in a.vehicles] == [v.footprint.tobytes() for v in b.vehicles]
    assert _same_appearance(a.appearance, b.appearance)
    assert _signature(generate_scene(124)) != _signature(a)


def test_occluders_off_keeps_roads_and_markings():
    on = generate_scene(7)
    off = generate_scene(7, SceneConfig(occluders=False))
    assert _signature(on) == _signature(off)
    assert off.vehicles == [] and off.poles == [] and off.facades == []


def test_scene_variety_and_ranges():
    kinds, lanes, has_vehicles, mid = set(), set(), 0, 0
    for seed in range(60):
        sc = generate_scene(seed)
        kinds.add(sc.info["junction"].split("-")[0])
        lanes.add(sc.info["lanes"][0])
        has_vehicles += bool(sc.vehicles)
        mid += bool(sc.info.get("midblock"))
        w = sc.roads[0].lane_width
        assert 2.8 <= w <= 3.8
        assert sc.road_area.is_valid and sc.road_area.contains(shapely.Point(0.0, 0.0))  # ego on the road
    assert kinds == {"none", "T", "X"}
    assert lanes == {1, 2, 3, 4}
    assert has_vehicles > 20 and mid > 0


def test_vehicles_on_the_road_and_clear_of_the_ego():
    ego = Polygon([(-1.0, -1.0), (4.0, -1.0), (4.0, 1.0), (-1.0, 1.0)])
    for seed in range(20):
        sc = generate_scene(seed)
        area = sc.road_area.buffer(0.5)
        for v in sc.vehicles:
            p = Polygon(v.footprint)
            assert area.contains(p)
            assert p.distance(ego) > 1.0
            assert v.z1 > v.z0 >= 0.0


def test_crossing_stripes_lie_inside_their_crossing():
    found = 0
    for seed in range(40):
        sc = generate_scene(seed)
        union = shapely.union_all([Polygon(c) for c in sc.crossings]) if sc.crossings else None
        for s in sc.stripes:
            found += 1
            assert union.buffer(1e-6).contains(Polygon(s))
        for c in sc.crossings:  # never under the ego car
            assert not Polygon(c).intersects(Polygon([(-1.0, -1.0), (4.0, -1.0), (4.0, 1.0), (-1.0, 1.0)]))
    assert found > 0


def test_negative_seed_is_an_error():
    with pytest.raises(ValueError, match="scene_seed"):
        generate_scene(-1)


def test_scene_seed_large_ints_work():
    sc = generate_scene(2**64 - 1)
    assert np.isfinite(sc.road_area.area)
