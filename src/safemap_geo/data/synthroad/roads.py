"""Road centre lines and the roads built on them: curvature integration, offset curves, road polygons.

Frames: a road is given in any planar frame (the scene generator builds it in a world frame and moves it
into the ego frame: x forward, y left, metres). Headings are radians, counter-clockwise from +x. A road's
*left* side is the side of its left normal ``(-sin h, cos h)``; traffic drives on the right, so the
``n_right`` lanes carry the road's own direction and the ``n_left`` lanes the opposite one.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import shapely
from shapely.geometry import LineString, Polygon

__all__ = ["Road", "integrate_curvature", "curvature_profile", "straight_road", "rigid_2d"]


def integrate_curvature(
    s: np.ndarray, kappa: np.ndarray, start_xy: tuple[float, float] = (0.0, 0.0), start_heading: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Integrate a curvature profile into a planar curve (straights, arcs and clothoids alike).

    Args:
        s: arc lengths (M,), increasing.
        kappa: curvature (M,) in 1/m at each ``s`` (positive turns left); piecewise-linear curvature gives
            clothoid transitions, constant curvature arcs.
        start_xy: position at ``s[0]``.
        start_heading: heading (rad) at ``s[0]``.

    Returns:
        ``xy`` (M, 2) and ``heading`` (M,) (continuous, not wrapped), trapezoidal integration.
    """
    ds = np.diff(s)
    heading = start_heading + np.concatenate([[0.0], np.cumsum(0.5 * (kappa[1:] + kappa[:-1]) * ds)])
    mid = 0.5 * (heading[1:] + heading[:-1])
    steps = np.stack([np.cos(mid) * ds, np.sin(mid) * ds], axis=1)
    xy = np.concatenate([np.zeros((1, 2)), np.cumsum(steps, axis=0)], axis=0) + np.asarray(
        start_xy, dtype=np.float64
    )
    return xy, heading


def curvature_profile(
    rng: np.random.Generator,
    s: np.ndarray,
    min_radius: float = 60.0,
    max_radius: float = 400.0,
    p_straight: float = 0.45,
    straight_zone: tuple[float, float] | None = None,
) -> np.ndarray:
    """A random curvature profile (M,): constant pieces (straights, arcs) joined by clothoids.

    Args:
        rng: the scene's generator.
        s: arc lengths (M,).
        min_radius, max_radius: radius range of the arcs (m).
        p_straight: probability that a piece is straight.
        straight_zone: ``(s0, s1)`` kept straight (e.g. around a junction), blended smoothly over 15 m.
    """
    knots_s, knots_k = [float(s[0])], []
    k = 0.0 if rng.random() < p_straight else float(rng.choice([-1, 1]) / rng.uniform(min_radius, max_radius))
    knots_k.append(k)
    cur = float(s[0])
    while cur < s[-1]:
        hold = rng.uniform(20.0, 90.0)
        trans = rng.uniform(10.0, 40.0)
        cur += hold
        knots_s.append(cur)
        knots_k.append(k)
        k = (
            0.0
            if rng.random() < p_straight
            else float(rng.choice([-1, 1]) / rng.uniform(min_radius, max_radius))
        )
        cur += trans
        knots_s.append(cur)
        knots_k.append(k)
    kappa = np.interp(s, knots_s, knots_k)
    if straight_zone is not None:
        s0, s1 = straight_zone
        ramp = 15.0
        w = np.clip(np.maximum(s0 - s, s - s1) / ramp, 0.0, 1.0)
        kappa = kappa * w
    return kappa


def rigid_2d(xy: np.ndarray, origin: np.ndarray, heading: float) -> np.ndarray:
    """Express points (M, 2) in a frame at ``origin`` (2,) rotated by ``heading`` (rad): ``R(-h) (p - o)``."""
    c, s = np.cos(heading), np.sin(heading)
    d = xy - origin
    return np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], axis=1)


@dataclass(frozen=True, eq=False)
class Road:
    """A two-way (or one-way) road along a sampled centre line.

    Attributes:
        xy: centre-line points (M, 2), metres, about 1 m apart.
        heading: centre-line heading (M,), radians.
        s: arc length (M,), metres.
        lane_width: metres.
        n_left: lanes on the left side (M,), float: fractional values are tapers of a lane-count change.
        n_right: lanes on the right side (M,), float.
        centre_style: ``"double"``, ``"solid"`` or ``"dashed"`` (the centre divider between the two sides).
    """

    xy: np.ndarray
    heading: np.ndarray
    s: np.ndarray
    lane_width: float
    n_left: np.ndarray
    n_right: np.ndarray
    centre_style: str = "solid"

    @property
    def normals(self) -> np.ndarray:
        """Left unit normals (M, 2)."""
        return np.stack([-np.sin(self.heading), np.cos(self.heading)], axis=1)

    @property
    def tangents(self) -> np.ndarray:
        """Unit tangents (M, 2)."""
        return np.stack([np.cos(self.heading), np.sin(self.heading)], axis=1)

    @property
    def left_width(self) -> np.ndarray:
        """Distance (M,) from the centre line to the left edge."""
        return self.n_left * self.lane_width

    @property
    def right_width(self) -> np.ndarray:
        """Distance (M,) from the centre line to the right edge."""
        return self.n_right * self.lane_width

    def offset(self, lateral: np.ndarray | float) -> np.ndarray:
        """Points (M, 2) at a lateral offset (scalar or (M,), metres, + left) from the centre line."""
        return self.xy + self.normals * np.asarray(lateral, dtype=np.float64).reshape(-1, 1)

    def at(self, s: float) -> tuple[np.ndarray, float, float, float]:
        """Centre point (2,), heading, left width and right width at arc length ``s`` (linear
        interpolation)."""
        x = np.interp(s, self.s, self.xy[:, 0])
        y = np.interp(s, self.s, self.xy[:, 1])
        h = float(np.interp(s, self.s, self.heading))
        return (
            np.array([x, y]),
            h,
            float(np.interp(s, self.s, self.left_width)),
            float(np.interp(s, self.s, self.right_width)),
        )

    def polygon(self) -> Polygon:
        """The road surface between its left and right edges (a valid polygon)."""
        left = self.offset(self.left_width)
        right = self.offset(-self.right_width)
        poly = Polygon(np.concatenate([left, right[::-1]], axis=0))
        if not poly.is_valid:
            poly = shapely.make_valid(poly)
            if poly.geom_type != "Polygon":
                poly = max(getattr(poly, "geoms", [poly]), key=lambda g: g.area)
        return poly

    def line(self, lateral: float, where: np.ndarray | None = None) -> list[LineString]:
        """The lines at a constant lateral offset, split where ``where`` (M,) bool is False."""
        pts = self.offset(lateral)
        if where is None:
            return [LineString(pts)]
        out = []
        idx = np.flatnonzero(where)
        if idx.size == 0:
            return out
        breaks = np.flatnonzero(np.diff(idx) > 1)
        starts = np.concatenate([[0], breaks + 1])
        ends = np.concatenate([breaks, [idx.size - 1]])
        for a, b in zip(starts, ends):
            if idx[b] - idx[a] >= 1:
                out.append(LineString(pts[idx[a] : idx[b] + 1]))
        return out

    def transformed(self, origin: np.ndarray, heading: float) -> Road:
        """The road expressed in the frame at ``origin`` with heading ``heading`` (see :func:`rigid_2d`)."""
        return replace(self, xy=rigid_2d(self.xy, origin, heading), heading=self.heading - heading)


def straight_road(
    centre: np.ndarray,
    heading: float,
    s_range: tuple[float, float],
    lane_width: float,
    n_left: float,
    n_right: float,
    centre_style: str = "solid",
    ds: float = 1.0,
) -> Road:
    """A straight road through ``centre`` (2,) along ``heading``, sampled over ``s_range`` (m) every
    ``ds``."""
    s = np.arange(s_range[0], s_range[1] + 0.5 * ds, ds)
    t = np.array([np.cos(heading), np.sin(heading)])
    xy = np.asarray(centre, dtype=np.float64)[None] + s[:, None] * t[None]
    m = s.size
    return Road(
        xy=xy,
        heading=np.full(m, heading),
        s=s - s[0],
        lane_width=lane_width,
        n_left=np.full(m, float(n_left)),
        n_right=np.full(m, float(n_right)),
        centre_style=centre_style,
    )
