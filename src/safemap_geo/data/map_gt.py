"""Map-frame HD-map geometry + an ego pose -> the three-class ego-frame GT instances (real data sets).

Shared by the nuScenes and Argoverse 2 loaders. The rules are StreamMapNet's ego-frame rules (the same
classes as MapTR, extracted in the ego frame of the key frame, x forward, y left, window x in [-30, 30],
y in [-15, 15] by default):

- ``divider`` (0): every divider line (nuScenes lane + road dividers; AV2 painted lane-segment boundaries)
  intersected with the window, one instance per piece;
- ``ped_crossing`` (1): the crossing polygons clipped to the window; crossings whose bounding boxes meet and
  whose long axes are near-parallel (``1 - |cos| < 0.01``, about 8 degrees) are merged (one crossing is
  often stored as several polygons); each result's exterior, counter-clockwise, closed;
- ``boundary`` (2): the outlines (exterior and holes) of the union of the drivable polygons (nuScenes
  road segments + lanes; AV2 drivable areas) clipped to the window, cut by the window shrunk by ``shrink``
  (0.2 m) so the window edge itself is never a boundary; exteriors clockwise, holes counter-clockwise.

Pieces shorter than ``min_length`` and crossings smaller than ``min_area`` are dropped (SynthRoad's rules,
:mod:`~safemap_geo.data.synthroad.gt`). Resampling and permutation sets are then the same as SynthRoad's
(:mod:`~safemap_geo.models.targets`, applied by the targets). ``docs/real_data.md`` explains how this
ego-frame GT differs from MapTR's lidar-frame GT.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import shapely
from shapely import affinity
from shapely.geometry import LinearRing, LineString, MultiLineString, Polygon, box
from shapely.strtree import STRtree

from safemap_geo.data.map_cleanup import clean_dividers
from safemap_geo.geometry.bev_grid import WINDOW
from safemap_geo.utils.conventions import CLASSES

__all__ = [
    "CLASSES",
    "WINDOW",
    "MapGeometry",
    "AV2_RULES",
    "NUSCENES_RULES",
    "GTRules",
    "clip_polyline",
    "ego_layer",
    "line_parts",
    "map_instances",
    "merge_parallel_crossings",
    "polygon_rings",
    "pose_2d",
    "pose_matrix_2d",
    "window_box",
]


def window_box(window) -> Polygon:
    """The map window ``((x_min, x_max), (y_min, y_max))`` (metres) as a shapely box, checked."""
    (x0, x1), (y0, y1) = window
    if not (x0 < x1 and y0 < y1):
        raise ValueError(f"window must be ((x_min, x_max), (y_min, y_max)) with min < max, got {window!r}")
    return box(x0, y0, x1, y1)


def line_parts(geom, merge: bool = True) -> list[LineString]:
    """The non-empty line pieces of a shapely geometry (a clipped line may come back as several or as
    points); with ``merge`` the pieces of a MultiLineString that touch end to end are merged first."""
    if geom.is_empty:
        return []
    if isinstance(geom, LineString):
        return [geom]
    if isinstance(geom, MultiLineString):
        if not merge:
            return list(geom.geoms)
        merged = shapely.line_merge(geom)
        return [merged] if isinstance(merged, LineString) else list(merged.geoms)
    out = []
    for g in getattr(geom, "geoms", []):
        out += line_parts(g, merge)
    return out


def clip_polyline(pts: np.ndarray, window=WINDOW, min_length: float = 1.0) -> list[np.ndarray]:
    """A polyline (P, 2) intersected with the window: the list of its pieces (Q, 2) at least ``min_length``
    long."""
    win = window if isinstance(window, Polygon) else window_box(window)
    line = LineString(np.asarray(pts, dtype=np.float64))
    return [np.asarray(p.coords) for p in line_parts(line.intersection(win)) if p.length >= min_length]


def polygon_rings(area, window=WINDOW, min_length: float = 1.0) -> list[np.ndarray]:
    """The contour of a (multi)polygon inside the window as separate polylines (MapTR's boundary rule)."""
    win = window_box(window)
    polys = [area] if isinstance(area, Polygon) else list(getattr(area, "geoms", []))
    out = []
    for poly in polys:
        if poly.is_empty:
            continue
        rings = [(poly.exterior, False)] + [(r, True) for r in poly.interiors]
        for ring, interior in rings:
            ring = LinearRing(ring)
            coords = np.asarray(ring.coords)
            if ring.is_ccw != interior:  # exterior clockwise, interiors counter-clockwise
                coords = coords[::-1]
            for part in line_parts(LineString(coords).intersection(win)):
                if part.length >= min_length:
                    out.append(np.asarray(part.coords))
    return out


@dataclass
class MapGeometry:
    """The map of one location in its own (global / city) frame, metres.

    Attributes:
        dividers: divider lines.
        crossings: pedestrian-crossing polygons.
        drivable: polygons whose union is the drivable area.
        divider_keys, crossing_keys: the map's own id of each divider / crossing (nuScenes tokens,
            Argoverse 2 lane-segment and crossing ids), one per geometry; empty when the map has none.
    """

    dividers: Sequence[LineString]
    crossings: Sequence[Polygon]
    drivable: Sequence[Polygon]
    divider_keys: Sequence[str] = ()
    crossing_keys: Sequence[str] = ()
    _trees: dict = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        for layer in ("dividers", "crossings"):
            keys = getattr(self, layer[:-1] + "_keys")
            if keys and len(keys) != len(getattr(self, layer)):
                raise ValueError(f"MapGeometry: {len(keys)} keys for {len(getattr(self, layer))} {layer}")

    def near_index(self, layer: str, footprint: Polygon) -> list[int]:
        """Indices (ascending) of the geometries of ``layer`` whose bounding boxes meet ``footprint``."""
        items = list(getattr(self, layer))
        if not items:
            return []
        if layer not in self._trees:
            self._trees[layer] = STRtree(items)
        return sorted(int(i) for i in self._trees[layer].query(footprint))

    def near(self, layer: str, footprint: Polygon) -> list:
        """The geometries of ``layer`` whose bounding boxes meet ``footprint`` (an STR-tree query)."""
        items = list(getattr(self, layer))
        return [items[i] for i in self.near_index(layer, footprint)]


def pose_2d(city_T_ego: np.ndarray) -> tuple[float, float, float]:
    """``(x, y, yaw)`` of a (4, 4) or (3, 3) ego pose in the map frame; yaw of the ego x axis, radians."""
    T = _checked_pose(city_T_ego)
    t = T[:2, -1]
    return float(t[0]), float(t[1]), float(np.arctan2(T[1, 0], T[0, 0]))


def _checked_pose(city_T_ego: np.ndarray) -> np.ndarray:
    T = np.asarray(city_T_ego, dtype=np.float64)
    if T.shape not in ((4, 4), (3, 3)) or not np.isfinite(T).all():
        raise ValueError(f"city_T_ego must be a finite (4, 4) or (3, 3) transform, got shape {T.shape}")
    return T


def pose_matrix_2d(x: float, y: float, yaw: float) -> np.ndarray:
    """The (4, 4) planar pose of ``(x, y, yaw)`` (yaw in radians about z): the inverse of :func:`pose_2d`."""
    T = np.eye(4)
    c, s = np.cos(yaw), np.sin(yaw)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:2, 3] = [x, y]
    return T


@dataclass(frozen=True)
class GTRules:
    """What differs between the data sets' GT rules (``docs/real_data.md``).

    Attributes:
        full_pose: move the map into the ego frame with the full 3-D inverse of ``city_T_ego`` (Argoverse 2,
            as StreamMapNet and MapTR; map points keep their z) instead of its x, y and yaw only (nuScenes,
            as its devkit).
        merge_crossings: merge near-parallel crossings whose boxes meet (nuScenes, StreamMapNet's rule);
            Argoverse 2 keeps each crossing on its own, as StreamMapNet's AV2 extractor.
        clean_dividers: the lane-graph divider clean-up of :mod:`~safemap_geo.data.map_cleanup` (Argoverse
            2: repeated lines, lines on a road boundary, pieces meeting end to start).
        clip_drivable_first: clip each drivable polygon to the window before their union (Argoverse 2, as
            StreamMapNet's AV2 extractor) instead of clipping the union: the same outline, but a boundary
            that closes inside the window starts at the vertex StreamMapNet's starts at.
    """

    full_pose: bool = False
    merge_crossings: bool = True
    clean_dividers: bool = False
    clip_drivable_first: bool = False


NUSCENES_RULES = GTRules()
AV2_RULES = GTRules(full_pose=True, merge_crossings=False, clean_dividers=True, clip_drivable_first=True)
_QUERY_MARGIN_M = 5.0  # the window's map-frame footprint is widened by this for a tilted pose


def _ego_mover(city_T_ego: np.ndarray, full_pose: bool):
    """``(to_ego, footprint_params)``: a function taking map-frame geometry to the 2-D ego frame, and the
    shapely affine parameters taking the ego window into the map frame (yaw-only)."""
    T = _checked_pose(city_T_ego)
    x, y, yaw = pose_2d(T)
    c, s = np.cos(yaw), np.sin(yaw)
    footprint = [c, -s, s, c, x, y]
    if not full_pose:
        # ego = R^T (p - t): [a, b, d, e, xoff, yoff] of shapely's 2D affine transform
        params = [c, s, -s, c, -(c * x + s * y), s * x - c * y]
        return (lambda g: shapely.force_2d(affinity.affine_transform(g, params))), footprint
    if T.shape != (4, 4):
        raise ValueError("the full 3-D pose needs a (4, 4) city_T_ego")
    M = np.linalg.inv(T)
    params = [*M[:3, :3].ravel().tolist(), *M[:3, 3].tolist()]
    return (lambda g: shapely.force_2d(affinity.affine_transform(g, params))), footprint


def _window_mover(city_T_ego: np.ndarray, window, rules: GTRules):
    """``(to_ego, footprint)``: the map -> 2-D ego mover and the window's (widened) map-frame footprint."""
    to_ego, params = _ego_mover(city_T_ego, rules.full_pose)
    footprint = affinity.affine_transform(window_box(window), params)  # the window in the map frame
    if rules.full_pose:
        footprint = footprint.buffer(_QUERY_MARGIN_M)
    return to_ego, footprint


def ego_layer(
    geometry: MapGeometry, city_T_ego: np.ndarray, layer: str, window=WINDOW, rules: GTRules = NUSCENES_RULES
) -> list[tuple[int, object]]:
    """``(index in the layer, the geometry in the 2-D ego frame)`` of the elements of ``layer``
    (``dividers``, ``crossings`` or ``drivable``) near the window, moved as :func:`map_instances` moves
    them."""
    if layer not in ("dividers", "crossings", "drivable"):
        raise ValueError(f"unknown map layer {layer!r}; valid layers are dividers, crossings, drivable")
    to_ego, footprint = _window_mover(city_T_ego, window, rules)
    items = list(getattr(geometry, layer))
    return [(i, to_ego(items[i])) for i in geometry.near_index(layer, footprint)]


def _long_axis(poly: Polygon) -> np.ndarray:
    """Unit direction of the longest side of a polygon's minimum rotated rectangle."""
    rect = np.asarray(poly.minimum_rotated_rectangle.exterior.coords)[:3]
    sides = rect[1:] - rect[:-1]
    lengths = np.linalg.norm(sides, axis=1)
    k = int(lengths.argmax())
    return sides[k] / max(lengths[k], 1e-12)


def _polygons(geom) -> list[Polygon]:
    if geom.is_empty:
        return []
    if isinstance(geom, Polygon):
        return [geom]
    return [g for g in getattr(geom, "geoms", []) if isinstance(g, Polygon) and not g.is_empty]


def merge_parallel_crossings(polys: Sequence[Polygon], max_one_minus_cos: float = 0.01) -> list[Polygon]:
    """Merge crossings whose bounding boxes meet and whose long axes are near-parallel (greedy, in order).

    Each polygon in turn (not yet merged) absorbs every later one that meets its bounding box and is
    parallel to it within ``1 - |cos| < max_one_minus_cos``; the unions are split into their polygons.
    """
    polys = [p for p in polys if not p.is_empty]
    remaining = list(range(len(polys)))
    out: list[Polygon] = []
    for i in range(len(polys)):
        if i not in remaining:
            continue
        remaining.remove(i)
        merged, axis = polys[i], _long_axis(polys[i])
        for j in list(remaining):
            if not box(*polys[i].bounds).intersects(box(*polys[j].bounds)):
                continue
            if 1.0 - abs(float(axis @ _long_axis(polys[j]))) < max_one_minus_cos:
                merged = merged.union(polys[j])
                remaining.remove(j)
        out.extend(_polygons(merged))
    return out


def _closed_ccw(poly: Polygon) -> np.ndarray:
    coords = np.asarray(shapely.simplify(poly, 1e-3).exterior.coords)
    if not LinearRing(coords).is_ccw:
        coords = coords[::-1]
    coords = coords.copy()
    coords[-1] = coords[0]
    return coords


def _dividers(geometry, to_ego, footprint, win) -> list[LineString]:
    return [
        piece
        for line in geometry.near("dividers", footprint)
        for piece in line_parts(to_ego(line).intersection(win))
    ]


def _crossings(geometry, to_ego, footprint, win, merge: bool) -> list[Polygon]:
    crossings = [
        q
        for p in geometry.near("crossings", footprint)
        for q in _polygons(shapely.make_valid(to_ego(p)).intersection(win))
    ]
    return merge_parallel_crossings(crossings) if merge else crossings


def _boundaries(geometry, to_ego, footprint, window, shrink: float, clip_first: bool) -> list[np.ndarray]:
    """Every boundary piece (no length limit): the outline of the drivable union cut by the shrunk window
    (the polygons clipped to the window before the union with ``clip_first``, else the union clipped)."""
    drivable = [shapely.make_valid(to_ego(p)) for p in geometry.near("drivable", footprint)]
    if not drivable:
        return []
    (x0, x1), (y0, y1) = window
    win = window_box(window)
    if clip_first:
        area = shapely.union_all([p.intersection(win) for p in drivable])
    else:
        area = shapely.union_all(drivable).intersection(win)
    inner = ((x0 + shrink, x1 - shrink), (y0 + shrink, y1 - shrink))
    return [line for poly in _polygons(area) for line in polygon_rings(poly, inner, 0.0)]


def map_instances(
    geometry: MapGeometry,
    city_T_ego: np.ndarray,
    window=WINDOW,
    shrink: float = 0.2,
    min_length: float = 1.0,
    min_area: float = 1.0,
    rules: GTRules = NUSCENES_RULES,
) -> tuple[list[np.ndarray], np.ndarray]:
    """The ego-frame GT instances of a map at an ego pose (module docstring).

    Args:
        geometry: the map in its own frame.
        city_T_ego: (4, 4) or (3, 3) pose of the ego in the map frame (x, y and yaw only, unless
            ``rules.full_pose``).
        window: ``((x_min, x_max), (y_min, y_max))`` metres in the ego frame.
        shrink: metres the window is shrunk by to cut boundaries.
        min_length: pieces shorter than this (m) are dropped (after the divider clean-up).
        min_area: crossings smaller than this (m^2) are dropped.
        rules: the data set's rules (:class:`GTRules`; nuScenes' by default).

    Returns:
        ``pts``: list of K float32 arrays (P_k, 2), ego-frame metres (dividers, crossings, boundaries);
        ``labels``: (K,) int64.
    """
    win = window_box(window)
    (x0, x1), (y0, y1) = window
    if not 0 <= shrink < min(x1 - x0, y1 - y0) / 2:
        raise ValueError(f"shrink must be >= 0 and less than half the window, got {shrink}")
    to_ego, footprint = _window_mover(city_T_ego, window, rules)
    dividers = _dividers(geometry, to_ego, footprint, win)
    boundaries = _boundaries(geometry, to_ego, footprint, window, shrink, rules.clip_drivable_first)
    if rules.clean_dividers:
        dividers = clean_dividers(dividers, [LineString(b) for b in boundaries])
    polys = _crossings(geometry, to_ego, footprint, win, rules.merge_crossings)
    out = [(np.asarray(d.coords)[:, :2], 0) for d in dividers if d.length >= min_length]
    out += [(_closed_ccw(p), 1) for p in polys if p.area >= min_area]
    out += [(b, 2) for b in boundaries if LineString(b).length >= min_length]
    pts = [np.asarray(p, dtype=np.float32) for p, _ in out]
    return pts, np.asarray([k for _, k in out], dtype=np.int64)
