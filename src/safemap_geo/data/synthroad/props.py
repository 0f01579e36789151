"""Scene props: appearance (colours, lighting), vehicles, poles and facades, placed around the roads.

Everything is in the ego frame (x forward, y left, z up, metres) and drawn from the generator passed in.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import Polygon, box

from safemap_geo.data.map_gt import line_parts
from safemap_geo.data.synthroad.roads import Road

__all__ = [
    "Prism",
    "Wall",
    "Appearance",
    "sample_appearance",
    "place_vehicles",
    "place_poles",
    "place_facades",
    "rect_quad",
    "choice_index",
]


@dataclass(frozen=True, eq=False)
class Prism:
    """A vertical prism (box): convex footprint (4, 2) in the ego frame, ``z`` from ``z0`` to ``z1``,
    colour."""

    footprint: np.ndarray
    z0: float
    z1: float
    colour: tuple[int, int, int]


@dataclass(frozen=True, eq=False)
class Wall:
    """A vertical facade strip along ground points (P, 2) from ``z = 0`` to ``height``, with optional window
    bands ``(z0, z1)`` drawn in ``window_colour``."""

    pts: np.ndarray
    height: float
    colour: tuple[int, int, int]
    bands: tuple[tuple[float, float], ...] = ()
    window_colour: tuple[int, int, int] = (50, 60, 75)


@dataclass(frozen=True, eq=False)
class Appearance:
    """Colours (RGB uint8 levels), texture and lighting of one scene (``patches``: ego-frame quads (4, 2))."""

    asphalt: tuple[int, int, int]
    sidewalk: tuple[int, int, int]
    kerb: tuple[int, int, int]
    grass: tuple[int, int, int]
    sky_horizon: tuple[int, int, int]
    sky_zenith: tuple[int, int, int]
    texture_strength: float
    texture_offset: tuple[int, int]
    haze_density: float
    exposure: float
    gamma: float
    white_balance: tuple[float, float, float]
    camera_gain_jitter: float
    sun_azimuth: float
    sun_elevation: float
    patches: tuple[np.ndarray, ...] = ()
    patch_shift: int = 0
    wear_seed: int = 0


# ---------------------------------------------------------------------------------------------------------
# helpers


def rect_quad(
    centre: np.ndarray, t: np.ndarray, n: np.ndarray, along: tuple[float, float], across: tuple[float, float]
):
    """Rectangle (4, 2), counter-clockwise, spanning ``along`` on tangent ``t`` and ``across`` on normal
    ``n``."""
    a = np.array([along[0], along[1], along[1], along[0]])[:, None]
    c = np.array([across[0], across[0], across[1], across[1]])[:, None]
    return np.asarray(centre, dtype=np.float64)[None] + a * np.asarray(t)[None] + c * np.asarray(n)[None]


def choice_index(rng: np.random.Generator, probs) -> int:
    """An index drawn with the given (unnormalised) probabilities (one uniform draw)."""
    cum = np.cumsum(probs)
    return min(int(np.searchsorted(cum, rng.random() * cum[-1], side="right")), len(cum) - 1)


def _u8(values) -> tuple[int, ...]:
    """Clip integer colour levels to [0, 255]."""
    return tuple(min(255, max(0, int(v))) for v in values)


def _nearest_s(road: Road, point=(0.0, 0.0)) -> float:
    """Arc length of the centre-line sample nearest to ``point``."""
    return float(road.s[int(np.argmin(np.linalg.norm(road.xy - np.asarray(point), axis=1)))])


def sample_appearance(rng: np.random.Generator, area) -> Appearance:
    """Colours, texture offsets, haze and lighting jitter of one scene (repair patches inside ``area``)."""
    a = int(rng.integers(55, 100))
    tint = rng.integers(-4, 5, size=3)
    asphalt = _u8(a + t for t in tint)
    s = int(rng.integers(145, 190))
    sidewalk = (s + int(rng.integers(0, 10)), s + int(rng.integers(-4, 6)), s - int(rng.integers(0, 12)))
    k = int(rng.integers(175, 220))
    grass = (int(rng.integers(60, 100)), int(rng.integers(95, 140)), int(rng.integers(40, 75)))
    overcast = rng.random() < 0.4
    if overcast:
        g = int(rng.integers(170, 225))
        horizon, zenith = (g, g, g + 4), (g - 25, g - 20, g - 10)
    else:
        horizon = (int(rng.integers(185, 225)), int(rng.integers(195, 230)), int(rng.integers(210, 240)))
        zenith = (int(rng.integers(70, 130)), int(rng.integers(120, 170)), int(rng.integers(190, 240)))
    patches = []
    for _ in range(int(rng.integers(0, 4))):  # darker repair patches on the asphalt (ego-frame quads)
        c = rng.uniform([-40, -12], [40, 12])
        h = rng.uniform(0, np.pi)
        t, n = np.array([np.cos(h), np.sin(h)]), np.array([-np.sin(h), np.cos(h)])
        lx, ly = rng.uniform(1.0, 5.0), rng.uniform(0.6, 2.5)
        quad = rect_quad(c, t, n, (-lx, lx), (-ly, ly))
        if area.contains(Polygon(quad)):
            patches.append(quad)
    return Appearance(
        asphalt=asphalt,
        sidewalk=_u8(sidewalk),
        kerb=(k, k, k - 5),
        grass=grass,
        sky_horizon=horizon,
        sky_zenith=_u8(zenith),
        texture_strength=float(rng.uniform(0.6, 1.2)),
        texture_offset=(int(rng.integers(0, 1 << 20)), int(rng.integers(0, 1 << 20))),
        haze_density=float(rng.uniform(0.003, 0.009)),
        exposure=float(rng.uniform(-1.0, 1.0)),
        gamma=float(rng.uniform(-1.0, 1.0)),
        white_balance=tuple(float(v) for v in rng.uniform(-1.0, 1.0, size=3)),
        camera_gain_jitter=float(rng.uniform(0.0, 1.0)),
        sun_azimuth=float(rng.uniform(-np.pi, np.pi)),
        sun_elevation=float(rng.uniform(np.deg2rad(20), np.deg2rad(70))),
        patches=tuple(patches),
        patch_shift=int(rng.integers(-14, 6)),
        wear_seed=int(rng.integers(0, 2**31 - 1)),
    )


_VEHICLES = (  # (length, width, height, weight)
    (4.5, 1.85, 1.5, 0.55),
    (4.9, 2.0, 1.8, 0.2),
    (5.6, 2.1, 2.4, 0.1),
    (9.0, 2.5, 3.2, 0.1),
    (12.0, 2.55, 3.2, 0.05),
)
_PAINT = (
    (200, 200, 205),
    (30, 30, 35),
    (120, 125, 130),
    (150, 30, 30),
    (30, 50, 110),
    (225, 225, 220),
    (90, 90, 70),
)


def place_vehicles(rng: np.random.Generator, roads: list[Road], area, rate: float = 3.0) -> list[Prism]:
    """Up to 8 (x2 with cabins) vehicles in the lanes near the ego, on the road and clear of each other."""
    out: list[Prism] = []
    taken = [Polygon([(-9.0, -1.7), (11.0, -1.7), (11.0, 1.7), (-9.0, 1.7)])]  # the ego and its lane ahead
    count = min(int(rng.poisson(rate)), 8)
    tries = 0
    inside = area.buffer(0.3)
    shapely.prepare(inside)
    while len(out) < 2 * count and tries < 12 * max(count, 1) and count > 0:
        tries += 1
        road = roads[0] if len(roads) == 1 or rng.random() < 0.8 else roads[1]
        d = rng.uniform(-45.0, 55.0)
        s = _nearest_s(road) + d
        if not (road.s[0] < s < road.s[-1]):
            continue
        c, h, wl, wr = road.at(s)
        side = 1 if rng.random() < 0.4 else -1
        n_side = int(np.floor((wl if side > 0 else wr) / road.lane_width + 1e-6))
        if n_side < 1:
            continue
        lane = int(rng.integers(0, n_side))
        lat = side * (lane + 0.5) * road.lane_width + rng.normal(0.0, 0.2)
        length, width, height, _ = _VEHICLES[choice_index(rng, [v[3] for v in _VEHICLES])]
        yaw = h + (np.pi if side > 0 else 0.0) + rng.normal(0.0, 0.03)
        centre = c + lat * np.array([-np.sin(h), np.cos(h)])
        t, n = np.array([np.cos(yaw), np.sin(yaw)]), np.array([-np.sin(yaw), np.cos(yaw)])
        fp = rect_quad(centre, t, n, (-length / 2, length / 2), (-width / 2, width / 2))
        poly = Polygon(fp)
        if not inside.contains(poly) or any(poly.distance(p) < 1.0 for p in taken):
            continue
        taken.append(poly)
        paint = _PAINT[int(rng.integers(0, len(_PAINT)))]
        body_h = height * (0.55 if height < 2.0 else 1.0)
        out.append(Prism(fp, 0.25, body_h, paint))
        if height < 2.0:  # a glass cabin on cars
            cabin = rect_quad(
                centre - 0.2 * length * t,
                t,
                n,
                (-0.28 * length, 0.22 * length),
                (-0.45 * width, 0.45 * width),
            )
            out.append(Prism(cabin, body_h, height, (40, 45, 55)))
    return out


def place_poles(rng: np.random.Generator, main: Road, area, sidewalk: float) -> list[Prism]:
    """Poles along both kerbs of the main road (on the sidewalk), none inside the road area."""
    if rng.random() < 0.25:
        return []
    out = []
    spacing = rng.uniform(18.0, 35.0)
    s_ego = _nearest_s(main)
    road_zone = area.buffer(0.4)
    shapely.prepare(road_zone)
    for side in (-1.0, 1.0):
        s = s_ego - 50.0 + rng.uniform(0.0, spacing)
        while s < s_ego + 60.0:
            c, h, wl, wr = main.at(s)
            off = (wl if side > 0 else -wr) + side * (0.6 + 0.3 * sidewalk)
            p = c + off * np.array([-np.sin(h), np.cos(h)])
            if not road_zone.contains(shapely.Point(p)):
                fp = rect_quad(p, np.array([1.0, 0.0]), np.array([0.0, 1.0]), (-0.13, 0.13), (-0.13, 0.13))
                out.append(Prism(fp, 0.0, rng.uniform(4.5, 8.5), (105, 108, 112)))
            s += spacing
    return out


def place_facades(rng: np.random.Generator, area, sidewalk: float) -> list[Wall]:
    """Facade strips along the outline of the road area beyond the sidewalk, with gaps."""
    if rng.random() < 0.35:
        return []
    setback = rng.uniform(0.5, 6.0)
    outline = area.buffer(sidewalk + 0.6 + setback, quad_segs=4)
    rings = [outline.exterior] if outline.geom_type == "Polygon" else [g.exterior for g in outline.geoms]
    near = box(-55.0, -45.0, 55.0, 45.0)
    out = []
    for ring in rings:
        for piece in line_parts(ring.intersection(near), merge=False):
            pos = rng.uniform(0.0, 10.0)
            while pos < piece.length - 4.0:
                seg = rng.uniform(8.0, 25.0)
                end = min(pos + seg, piece.length)
                ts = np.linspace(pos, end, max(2, int((end - pos) / 6.0) + 1))
                pts = shapely.get_coordinates(shapely.line_interpolate_point(piece, ts))
                g = int(rng.integers(90, 200))
                colour = (
                    g + int(rng.integers(-20, 25)),
                    g + int(rng.integers(-15, 15)),
                    g + int(rng.integers(-25, 10)),
                )
                height = rng.uniform(4.0, 14.0)
                floor = rng.uniform(2.8, 3.6)
                bands = tuple((z + 0.9, z + floor - 0.7) for z in np.arange(0.0, height - floor + 0.5, floor))
                glass = int(rng.integers(35, 80))
                out.append(Wall(pts, height, _u8(colour), bands, (glass, glass + 8, glass + 18)))
                pos = end + rng.uniform(2.0, 12.0)
    return out
