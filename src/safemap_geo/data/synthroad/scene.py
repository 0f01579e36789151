"""Procedural driving scenes: road networks, markings, crossings and 3D occluders, in the ego frame.

A scene is generated from one ``numpy`` seed (the *scene seed*) and nothing else. Independent child streams
drive the layout, the appearance and the occluders, so switching occluders off (or changing how they look)
never changes the roads or the ground truth.

Layout: a long main road (straights, arcs and clothoids from an integrated curvature profile; 1-4 lanes per
direction, lane width 2.8-3.8 m; optional lane-count change with a taper), optionally a T- or X-junction with
a straight crossing road (rounded kerbs), zebra crossings on the junction arms and optional mid-block
crossings. The ego drives on a right-hand lane of the main road with lateral and heading jitter. Everything
is returned in the ego frame (x forward, y left, z up, metres).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import shapely
from shapely.geometry import LineString, Polygon, box

from safemap_geo.data.map_gt import line_parts
from safemap_geo.data.synthroad.props import (
    Appearance,
    Prism,
    Wall,
    choice_index,
    place_facades,
    place_poles,
    place_vehicles,
    rect_quad,
    sample_appearance,
)
from safemap_geo.data.synthroad.roads import Road, curvature_profile, integrate_curvature, straight_road

__all__ = ["SceneConfig", "Divider", "Prism", "Wall", "Appearance", "Scene", "generate_scene"]


@dataclass(frozen=True)
class SceneConfig:
    """Knobs of the scene distribution (defaults give varied but not adversarial scenes).

    Attributes:
        lane_width: range (m).
        lane_probs: probabilities of 1..4 lanes per direction on the main road.
        p_junction: probability of a junction near the ego; ``p_cross`` of it being an X (else a T).
        p_midblock: probability of a mid-block zebra crossing.
        p_lane_change: probability of a lane-count change (taper) near the ego.
        p_zebra_arm: probability of a zebra on each junction arm.
        occluders: vehicles, poles and facades on/off.
        vehicle_rate: mean number of vehicles near the ego.
        extent: half sizes (x, y) of the region the scene is built for (m): the renderer's raster.
    """

    lane_width: tuple[float, float] = (2.8, 3.8)
    lane_probs: tuple[float, float, float, float] = (0.35, 0.35, 0.2, 0.1)
    p_junction: float = 0.55
    p_cross: float = 0.5
    p_midblock: float = 0.3
    p_lane_change: float = 0.25
    p_zebra_arm: float = 0.6
    occluders: bool = True
    vehicle_rate: float = 3.0
    extent: tuple[float, float] = (60.0, 40.0)


@dataclass(frozen=True, eq=False)
class Divider:
    """A painted divider piece: ego-frame points (P, 2); style ``dashed``/``solid``/``double``; paint
    colour."""

    pts: np.ndarray
    style: str
    colour: tuple[int, int, int]
    width: float
    dash: tuple[float, float] = (3.0, 6.0)
    phase: float = 0.0


@dataclass(frozen=True, eq=False)
class Scene:
    """One generated scene in the ego frame.

    Attributes:
        roads: the roads (main first).
        road_area: union of the road surfaces (rounded junction corners), clipped to the scene region.
        sidewalk_width: width of the sidewalk band beyond the kerb (0: grass at the kerb).
        kerb_width: width of the painted kerb stone (m).
        dividers: painted divider pieces (after cuts at junctions and crossings).
        crossings: zebra crossing rectangles (4, 2), counter-clockwise.
        stripes: zebra stripe quads (4, 2).
        vehicles, poles: prisms; facades: walls.
        appearance: colours and lighting.
        info: a few layout facts (junction type, lane counts) for galleries and debugging.
    """

    roads: list[Road]
    road_area: Polygon
    sidewalk_width: float
    kerb_width: float
    dividers: list[Divider]
    crossings: list[np.ndarray]
    stripes: list[np.ndarray]
    vehicles: list[Prism] = field(default_factory=list)
    poles: list[Prism] = field(default_factory=list)
    facades: list[Wall] = field(default_factory=list)
    appearance: Appearance | None = None
    info: dict = field(default_factory=dict)


# ---------------------------------------------------------------------------------------------------------
# layout


def _main_road(rng: np.random.Generator, cfg: SceneConfig, s_ego: float, s_junction: float | None) -> Road:
    w = rng.uniform(*cfg.lane_width)
    n_right = 1 + choice_index(rng, cfg.lane_probs)
    n_left = 1 + choice_index(rng, cfg.lane_probs)
    if s_junction is not None:  # keep junction roads moderate: at most 3 lanes per direction
        n_right, n_left = min(n_right, 3), min(n_left, 3)
    length = 2 * s_ego
    s = np.arange(0.0, length + 0.5, 1.0)
    half = max(n_left, n_right) * w
    zone = None if s_junction is None else (s_junction - 40.0, s_junction + 40.0)
    kappa = curvature_profile(rng, s, min_radius=max(60.0, 3.5 * half), straight_zone=zone)
    xy, heading = integrate_curvature(s, kappa)
    nr = np.full(s.size, float(n_right))
    nl = np.full(s.size, float(n_left))
    far_from_junction = s_junction is None
    s_change = s_ego + rng.uniform(-25.0, 35.0)
    if s_junction is not None and abs(s_change - s_junction) > 55.0:
        far_from_junction = True
    if far_from_junction and rng.random() < cfg.p_lane_change:
        taper = rng.uniform(20.0, 40.0)
        for arr, n0 in ((nr, n_right), (nl, n_left)):
            if arr is nl and rng.random() < 0.6:
                continue
            n1 = n0 + (1 if n0 == 1 else -1 if n0 == 4 else int(rng.choice([-1, 1])))
            # the change happens at s_change, ahead of or behind the ego
            arr[:] = np.interp(s, [s_change, s_change + taper], [n0, n1])
    style = ["double", "solid", "dashed"][choice_index(rng, (0.45, 0.3, 0.25))]
    if max(n_left, n_right) >= 3 and style == "dashed":
        style = "double"
    return Road(xy, heading, s, w, nl, nr, style)


def _crop(road: Road, radius: float) -> Road:
    """The contiguous part of a road (in the ego frame) around its sample nearest the origin, within
    ``radius``."""
    d = np.linalg.norm(road.xy, axis=1)
    i = int(np.argmin(d))
    far = d > radius
    lo = i - int(np.argmax(far[i::-1])) if far[: i + 1].any() else 0
    hi = i + int(np.argmax(far[i:])) if far[i:].any() else road.s.size - 1
    sl = slice(lo, hi + 1)
    return Road(
        road.xy[sl],
        road.heading[sl],
        road.s[sl],
        road.lane_width,
        road.n_left[sl],
        road.n_right[sl],
        road.centre_style,
    )


def _divider_lines(road: Road) -> list[tuple[LineString, str]]:
    """Centre-line divider and lane dividers of one road (before cuts), with their kind."""
    out: list[tuple[LineString, str]] = []
    both = (road.n_left > 0.99) & (road.n_right > 0.99)
    out += [(ln, "centre") for ln in road.line(0.0, both)]
    kmax = int(np.ceil(max(road.n_left.max(), road.n_right.max())))
    for k in range(1, kmax):
        for side, n in ((-1.0, road.n_right), (1.0, road.n_left)):
            exists = n >= k + 1 - 1e-6
            out += [(ln, "lane") for ln in road.line(side * k * road.lane_width, exists)]
    return out


def _zebra(road: Road, s: float, width: float, stripe: float, period: float):
    centre, h, wl, wr = road.at(s)
    t = np.array([np.cos(h), np.sin(h)])
    n = np.array([-np.sin(h), np.cos(h)])
    stripes = []
    span = wl + wr - 0.6
    count = max(1, int((span - stripe) // period) + 1)
    start = -wr + 0.3 + 0.5 * (span - (count - 1) * period - stripe)
    for i in range(count):
        c0 = start + i * period
        stripes.append(rect_quad(centre, t, n, (-width / 2, width / 2), (c0, c0 + stripe)))
    # the crossing's outline is flush with its outer stripes, so the GT ring is the painted extent
    rect = rect_quad(centre, t, n, (-width / 2, width / 2), (start, start + (count - 1) * period + stripe))
    return rect, stripes


def _place_ego(rng: np.random.Generator, cfg: SceneConfig, main: Road, s_ego: float) -> tuple[Road, int]:
    """The main road in the ego frame (cropped to the scene) and the ego's lane: a right-hand lane that
    exists all around the ego (never a tapering one), a small lateral offset and yaw."""
    near = np.abs(main.s - s_ego) <= 40.0
    n_lanes = max(1, int(np.floor(main.n_right[near].min() + 1e-6)))
    lane = int(rng.integers(0, n_lanes))
    lateral = -(lane + 0.5) * main.lane_width + float(np.clip(rng.normal(0.0, 0.25), -0.5, 0.5))
    c_ego, h_ego, _, _ = main.at(s_ego)
    p_ego = c_ego + lateral * np.array([-np.sin(h_ego), np.cos(h_ego)])
    yaw_ego = h_ego + np.deg2rad(float(np.clip(rng.normal(0.0, 2.0), -5.0, 5.0)))
    return _crop(main.transformed(p_ego, yaw_ego), radius=float(np.hypot(*cfg.extent)) + 40.0), lane


def _junction(
    rng: np.random.Generator, cfg: SceneConfig, main: Road, s_junction: float, corner_r: float, zebra_w: float
) -> tuple[Road, list[tuple[Road, float]], dict]:
    """The crossing road of a junction at ``s_junction`` on ``main`` (X, T-left or T-right), the crossings
    planned on its arms ``(road, arc length)`` and its ``info`` entries."""
    kind = "X" if rng.random() < cfg.p_cross else ("T-left" if rng.random() < 0.5 else "T-right")
    c_j, h_j, wl_j, wr_j = main.at(s_junction)
    delta = np.deg2rad(rng.uniform(-15.0, 15.0))
    phi = h_j + np.pi / 2 + delta
    wc = rng.uniform(*cfg.lane_width)
    nc = 1 + choice_index(rng, (0.6, 0.4))
    length = 150.0
    s_range = {"X": (-length, length), "T-left": (0.0, length), "T-right": (-length, 0.0)}[kind]
    style = ["double", "solid", "dashed"][choice_index(rng, (0.4, 0.3, 0.3))]
    cross_road = _crop(
        straight_road(c_j, phi, s_range, wc, nc, nc, style), float(np.hypot(*cfg.extent)) + 40.0
    )
    s_jc = -s_range[0]  # the junction's arc length on the crossing road
    half_c = nc * wc
    tan_d, cos_d = abs(np.tan(delta)), np.cos(delta)
    specs: list[tuple[Road, float]] = []  # each crossing clears the rounded corner
    d_main = half_c / cos_d + max(wl_j, wr_j) * tan_d + 0.6 * corner_r + zebra_w / 2 + 0.8
    for sign in (-1.0, 1.0):
        if rng.random() < cfg.p_zebra_arm:
            specs.append((main, s_junction + sign * d_main))
    for sign in {"X": (-1.0, 1.0), "T-left": (1.0,), "T-right": (-1.0,)}[kind]:
        d_c = (wl_j if sign > 0 else wr_j) / cos_d + half_c * tan_d + 0.6 * corner_r + zebra_w / 2 + 0.8
        if rng.random() < cfg.p_zebra_arm:
            specs.append((cross_road, s_jc + sign * d_c))
    return cross_road, specs, {"junction": kind, "cross_lanes": nc}


def _road_area(roads: list[Road], cfg: SceneConfig, corner_r: float) -> tuple[Polygon, list]:
    """The road area clipped to the scene region (junction corners rounded by a morphological closing) and
    each road's clipped polygon."""
    ex, ey = cfg.extent
    region = box(-ex - 25.0, -ey - 25.0, ex + 25.0, ey + 25.0)
    polys = []
    for r in roads:  # fewer vertices on straight stretches make every later buffer cheaper
        p = shapely.simplify(r.polygon(), 0.01, preserve_topology=False)
        polys.append((p if p.is_valid else r.polygon()).intersection(region))
    area = shapely.union_all(polys)
    if len(roads) > 1:
        area = area.buffer(corner_r, quad_segs=6).buffer(-corner_r, quad_segs=6)
    if area.geom_type != "Polygon":
        area = max(getattr(area, "geoms", [area]), key=lambda g: g.area)
    return area, polys


def _crossings(specs, main: Road, s_ego: float, width: float, stripe: float, period: float):
    """``(outlines, stripes, outline polygons)`` of the planned crossings that fit on their road and are
    not under the ego car."""
    crossings, stripes, polygons = [], [], []
    for road, s_z in specs:
        if not (road.s[0] + 5.0 < s_z < road.s[-1] - 5.0):
            continue
        if road is main and abs(s_z - s_ego) < width / 2 + 5.0:
            continue
        rect, st = _zebra(road, s_z, width, stripe, period)
        crossings.append(rect)
        stripes += st
        polygons.append(Polygon(rect))
    return crossings, stripes, polygons


def _dividers(app: np.random.Generator, cfg: SceneConfig, roads: list[Road], polys, zebras, corner_r: float):
    """The painted dividers of every road, cut at the junction and around the crossings, with their paint."""
    wv = int(app.integers(205, 246))
    white = (wv, wv, wv - int(app.integers(0, 12)))
    yellow = (int(app.integers(215, 245)), int(app.integers(180, 212)), int(app.integers(50, 110)))
    centre_colour = yellow if app.random() < 0.6 else white
    mark_w = app.uniform(0.2, 0.28)
    dash = (app.uniform(2.0, 3.5), app.uniform(3.0, 6.0))
    zebra_cut = [shapely.union_all([p.buffer(0.5) for p in zebras])] if zebras else []
    # each road is cut where the other one runs (the junction)
    others = [[polys[1 - i].buffer(corner_r + 1.0, quad_segs=4)] if len(roads) > 1 else [] for i in range(2)]
    ex, ey = cfg.extent
    scene_box = box(-ex - 5.0, -ey - 5.0, ex + 5.0, ey + 5.0)
    dividers: list[Divider] = []
    for road, cuts in zip(roads, others, strict=False):
        cut = shapely.union_all(cuts + zebra_cut)
        for line, kind in _divider_lines(road):
            geom = line.intersection(scene_box)
            if not cut.is_empty:
                geom = geom.difference(cut)
            for piece in line_parts(geom, merge=False):
                if piece.length < 1.0:
                    continue
                pts = np.asarray(piece.coords, dtype=np.float64)
                style, colour = (road.centre_style, centre_colour) if kind == "centre" else ("dashed", white)
                dividers.append(Divider(pts, style, colour, mark_w, dash, app.uniform(0, 9)))
    return dividers


def generate_scene(scene_seed: int, cfg: SceneConfig | None = None) -> Scene:
    """Generate the scene of ``scene_seed`` (an int >= 0). Deterministic; no global random state is used.

    Args:
        scene_seed: the scene's seed (see :func:`safemap_geo.data.synthroad.dataset.scene_seed`).
        cfg: scene distribution; default :class:`SceneConfig`.

    Returns:
        :class:`Scene` in the ego frame.
    """
    cfg = cfg or SceneConfig()
    if int(scene_seed) < 0:
        raise ValueError(f"scene_seed must be >= 0, got {scene_seed}")
    geo_ss, app_ss, occ_ss = np.random.SeedSequence(int(scene_seed)).spawn(3)
    rng = np.random.default_rng(geo_ss)

    s_ego = 160.0
    has_junction = rng.random() < cfg.p_junction
    s_junction = s_ego + rng.uniform(-30.0, 45.0) if has_junction else None
    main, lane = _place_ego(rng, cfg, _main_road(rng, cfg, s_ego, s_junction), s_ego)
    roads = [main]
    info: dict = {"junction": "none", "lanes": (int(main.n_right[0]), int(main.n_left[0])), "ego_lane": lane}

    corner_r = rng.uniform(4.0, 9.0)
    zebra_w = rng.uniform(3.0, 5.0)
    stripe_w = rng.uniform(0.45, 0.6)
    stripe_p = stripe_w + rng.uniform(0.45, 0.7)
    zebra_specs: list[tuple[Road, float]] = []
    if has_junction:
        cross_road, zebra_specs, junction_info = _junction(rng, cfg, main, s_junction, corner_r, zebra_w)
        roads.append(cross_road)
        info.update(junction_info)
    if rng.random() < cfg.p_midblock:
        s_mid = s_ego + rng.uniform(-20.0, 40.0)
        if abs(s_mid - s_ego) > 8.0 and (s_junction is None or abs(s_mid - s_junction) > 40.0):
            zebra_specs.append((main, s_mid))
            info["midblock"] = True

    area, polys = _road_area(roads, cfg, corner_r)
    crossings, stripes, zebra_polys = _crossings(zebra_specs, main, s_ego, zebra_w, stripe_w, stripe_p)
    app = np.random.default_rng(app_ss)
    dividers = _dividers(app, cfg, roads, polys, zebra_polys, corner_r)
    sidewalk = 0.0 if app.random() < 0.2 else app.uniform(2.0, 5.0)
    appearance = sample_appearance(app, area)
    occ = np.random.default_rng(occ_ss)
    vehicles, poles, facades = ([], [], [])
    if cfg.occluders:
        vehicles = place_vehicles(occ, roads, area, cfg.vehicle_rate)
        poles = place_poles(occ, main, area, sidewalk)
        facades = place_facades(occ, area, sidewalk)
    return Scene(
        roads=roads,
        road_area=area,
        sidewalk_width=sidewalk,
        kerb_width=float(app.uniform(0.25, 0.4)),
        dividers=dividers,
        crossings=crossings,
        stripes=stripes,
        vehicles=vehicles,
        poles=poles,
        facades=facades,
        appearance=appearance,
        info=info,
    )
