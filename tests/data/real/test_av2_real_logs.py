"""Argoverse 2 GT on a real log's map (``tests/data/real/av2_logs``: the map archive and four
``city_SE3_egovehicle`` rows of log adcf7d18-0510-35b0-a2fa-b4cea13a6d76, from the av2-api test data,
CC BY-NC-SA 4.0, see the NOTICE there) at the log's four real poses and at three poses placed on its lanes
(the log drives past no painted line on the road edge and no island; these poses see some).

The checks are computed here from the raw JSON and the raw pose rows (numpy and shapely only): every GT
point lies on the map geometry it comes from, moved by the full 3-D pose; the window holds every point; no
two dividers repeat one line, none lies on a road boundary, none meets another end to start; the counts per
class are those StreamMapNet's ``AV2MapExtractor`` gives at these poses (pieces of at least 1 m, crossings of
at least 1 m^2; docs/results/2026-12-23_av2_real_logs.md).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow.feather as feather
import pytest
import shapely
from shapely.geometry import LineString, MultiLineString, Polygon, box

from safemap_geo.data.map_gt import AV2_RULES, NUSCENES_RULES, map_instances
from safemap_geo.data.real.av2_map import load_av2_map
from safemap_geo.data.real.base import pose_matrix

LOG = Path(__file__).parent / "av2_logs" / "adcf7d18-0510-35b0-a2fa-b4cea13a6d76"
WIN = ((-30.0, 30.0), (-15.0, 15.0))
ON = 1e-3  # metres: a GT point lies on its map geometry
# pose -> (dividers, crossings, boundaries, crossings cut by the window edge), as StreamMapNet's
# AV2MapExtractor counts them at that pose (dividers >= 1 m, crossings >= 1 m^2); "t=<ns>": a logged pose,
# "lane <id>": a pose on that lane segment (:func:`_lane_pose`)
EXPECTED = {
    "t=315973157899927214": (5, 3, 2, 3),
    "t=315973164699927213": (5, 3, 2, 2),
    "t=315973169299927214": (9, 4, 4, 2),
    "t=315973173842441186": (8, 4, 4, 2),
    "lane 42806873": (6, 3, 6, 0),
    "lane 42806338": (3, 3, 6, 0),
    "lane 42812494": (4, 2, 4, 2),
}
# the boundary closing inside the window at "lane 42812494" (an island's outline) starts here in
# StreamMapNet's extractor
RING_POSE, RING_START = "lane 42812494", (10.81076922, 7.1754509)


def _quat_matrix(w: float, x: float, y: float, z: float) -> np.ndarray:
    """(3, 3) rotation of a unit quaternion (w, x, y, z)."""
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


MAP = json.loads(next((LOG / "map").glob("log_map_archive_*.json")).read_text())
ROWS = feather.read_table(str(LOG / "city_SE3_egovehicle.feather")).to_pydict()


def _lane_pose(lane_id: str) -> np.ndarray:
    """(4, 4) city_T_ego at the middle of a lane segment: x along its centre line (with its slope, from 40 %
    to 60 % of its length), y towards its left boundary, z = x cross y."""
    seg = MAP["lane_segments"][lane_id]
    left, right = (
        LineString([(p["x"], p["y"], p["z"]) for p in seg[f"{s}_lane_boundary"]]) for s in ("left", "right")
    )

    def at(line: LineString, f: float) -> np.ndarray:
        return np.array(line.interpolate(f, normalized=True).coords[0])

    c0, c1 = (at(left, 0.4) + at(right, 0.4)) / 2, (at(left, 0.6) + at(right, 0.6)) / 2
    x = (c1 - c0) / np.linalg.norm(c1 - c0)
    y = at(left, 0.5) - at(right, 0.5)
    y = y - x * (x @ y)
    y /= np.linalg.norm(y)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, y, np.cross(x, y)], axis=1)
    T[:3, 3] = (c0 + c1) / 2
    return T


def _poses() -> dict[str, np.ndarray]:
    out = {}
    for i, t in enumerate(ROWS["timestamp_ns"]):
        T = np.eye(4)
        T[:3, :3] = _quat_matrix(*(ROWS[k][i] for k in ("qw", "qx", "qy", "qz")))
        T[:3, 3] = [ROWS[k][i] for k in ("tx_m", "ty_m", "tz_m")]
        out[f"t={t}"] = T
    for name in EXPECTED:
        if name.startswith("lane "):
            out[name] = _lane_pose(name.split()[1])
    return out


POSES = _poses()


def _ego(points: list[dict], T: np.ndarray) -> np.ndarray:
    """(P, 2) ego-frame x, y of map points: R^T (p - t) with the full rotation."""
    p = np.array([[q["x"], q["y"], q["z"]] for q in points])
    return ((p - T[:3, 3]) @ T[:3, :3])[:, :2]


def _map_lines(T: np.ndarray) -> dict[str, list[LineString]]:
    """The map's painted lane boundaries, drivable-area outlines and crossing outlines in the ego frame."""
    segs = MAP["lane_segments"].values()
    painted = [
        LineString(_ego(s[f"{side}_lane_boundary"], T))
        for s in segs
        for side in ("right", "left")
        if s[f"{side}_lane_mark_type"] not in ("NONE", "UNKNOWN")
    ]
    areas = [np.vstack([a := _ego(d["area_boundary"], T), a[:1]]) for d in MAP["drivable_areas"].values()]
    crossings = [
        np.vstack([c := np.vstack([_ego(x["edge1"], T), _ego(x["edge2"], T)[::-1]]), c[:1]])
        for x in MAP["pedestrian_crossings"].values()
    ]
    return {
        "painted": painted,
        "areas": [LineString(a) for a in areas],
        "crossings": [LineString(c) for c in crossings],
    }


def _off(points: np.ndarray, lines: list[LineString]) -> float:
    """The largest distance of a point (P, 2) to the nearest of ``lines``."""
    return float(shapely.distance(shapely.points(points[:, :2]), MultiLineString(lines)).max())


def _near_fraction(a: np.ndarray, b: np.ndarray, radius: float = 0.3) -> float:
    """The share of the shorter line (sampled every 0.1 m) lying within ``radius`` of the other line."""
    la, lb = sorted((LineString(a), LineString(b)), key=lambda g: g.length)
    samples = shapely.line_interpolate_point(la, np.arange(0.0, la.length + 1e-9, 0.1))
    return float(np.mean(shapely.distance(samples, lb) < radius))


def _on_edge(p: np.ndarray) -> np.ndarray:
    (x0, x1), (y0, y1) = WIN
    return (np.abs(np.abs(p[:, 0]) - x1) < 1e-4) | (np.abs(np.abs(p[:, 1]) - y1) < 1e-4)


GEOMETRY = load_av2_map(LOG)


def _gt(T: np.ndarray, rules=AV2_RULES) -> list[list[np.ndarray]]:
    """The GT instances per class (dividers, crossings, boundaries), each (P, 2) float64."""
    pts, labels = map_instances(GEOMETRY, T, WIN, rules=rules)
    return [[p.astype(np.float64) for p, lab in zip(pts, labels) if lab == k] for k in range(3)]


def test_the_shipped_poses_are_the_expected_real_rows():
    assert sorted(POSES) == sorted(EXPECTED)
    for i, t in enumerate(ROWS["timestamp_ns"]):
        T = POSES[f"t={t}"]
        q = [ROWS[k][i] for k in ("qw", "qx", "qy", "qz")]
        np.testing.assert_allclose(pose_matrix(q, T[:3, 3]), T, atol=1e-12)
        assert 0.5 < np.degrees(np.arccos(T[2, 2])) < 2.0  # real poses tilt: the full 3-D pose matters


@pytest.mark.parametrize("stamp", sorted(EXPECTED))
def test_real_log_gt_counts_and_window(stamp):
    dividers, crossings, boundaries = _gt(POSES[stamp])
    n_cut = sum(bool(_on_edge(c).any()) for c in crossings)
    assert (len(dividers), len(crossings), len(boundaries), n_cut) == EXPECTED[stamp]
    for p in dividers + crossings + boundaries:
        assert p.shape[1] == 2 and np.isfinite(p).all()
        assert (np.abs(p[:, 0]) <= 30.0 + 1e-4).all() and (np.abs(p[:, 1]) <= 15.0 + 1e-4).all()
    # crossings counted straight from the map: polygons meeting the window over at least 1 m^2
    win = box(-30.0, -15.0, 30.0, 15.0)
    lines = _map_lines(POSES[stamp])["crossings"]
    assert sum(Polygon(c.coords).intersection(win).area >= 1.0 for c in lines) == len(crossings)


@pytest.mark.parametrize("stamp", sorted(EXPECTED))
def test_real_log_gt_lies_on_the_map_moved_by_the_full_pose(stamp):
    T = POSES[stamp]
    dividers, crossings, boundaries = _gt(T)
    lines = _map_lines(T)
    assert _off(np.vstack(dividers), lines["painted"]) < ON
    assert _off(np.vstack(boundaries), lines["areas"]) < ON
    inside = np.vstack([c[~_on_edge(c)] for c in crossings])
    assert _off(inside, lines["crossings"]) < ON
    for c in crossings:  # closed, counter-clockwise
        np.testing.assert_array_equal(c[0], c[-1])
        assert Polygon(c).exterior.is_ccw
    # x, y and yaw only put the outline millimetres off the map (3 to 16 here): the check above would see it
    yaw_only = _gt(T, NUSCENES_RULES)
    assert all(p.shape[1] == 2 for c in yaw_only for p in c)
    assert _off(np.vstack(yaw_only[2]), lines["areas"]) > 2 * ON


def _painted_pieces(T: np.ndarray) -> list[np.ndarray]:
    """The painted lane boundaries clipped to the window, pieces of at least 1 m, before any clean-up."""
    win = box(-30.0, -15.0, 30.0, 15.0)
    raw = [g for line in _map_lines(T)["painted"] if (g := line.intersection(win)).geom_type == "LineString"]
    return [np.asarray(g.coords)[:, :2] for g in raw if g.length >= 1.0]


def test_real_map_holds_what_the_clean_up_removes():
    """Repeated lines at every pose, painted lines on the road edge at the lane poses: the checks of
    :func:`test_real_log_dividers_cleaned_up` can fail on this map."""
    on_edge = []
    for name, T in POSES.items():
        raw = _painted_pieces(T)
        assert max(_near_fraction(a, b) for i, a in enumerate(raw) for b in raw[i + 1 :]) > 0.9
        assert len(raw) > 2 * EXPECTED[name][0]
        if name.startswith("lane "):
            on_edge.append(max(_near_fraction(a, b) for a in raw for b in _gt(T)[2]))
    assert max(on_edge) > 0.9


def test_real_log_closed_boundary_starts_where_streammapnet_starts_it():
    T = POSES[RING_POSE]
    closed = [b for b in _gt(T)[2] if np.allclose(b[0], b[-1])]
    assert len(closed) == 1
    assert np.hypot(*(closed[0][0] - RING_START)) < ON
    island = Polygon(closed[0])
    # a hole of the drivable area: counter-clockwise (drivable area on its right), its inside drivable nowhere
    assert island.exterior.is_ccw
    inside = island.representative_point()
    assert not any(Polygon(a.coords).contains(inside) for a in _map_lines(T)["areas"])


@pytest.mark.parametrize("stamp", sorted(EXPECTED))
def test_real_log_dividers_cleaned_up(stamp):
    dividers, _, boundaries = _gt(POSES[stamp])
    for i, a in enumerate(dividers):
        for b in dividers[i + 1 :]:
            assert _near_fraction(a, b) < 0.2  # no repeated line
            ends = [np.hypot(*(p - q)) for p in (a[0], a[-1]) for q in (b[0], b[-1])]
            assert min(ends) >= 0.1  # pieces meeting end to start are joined
        for b in boundaries:
            assert _near_fraction(a, b) < 0.2  # no divider on a road boundary
