"""Vectorized HD-map ground truth of a SynthRoad scene, following MapTR's extraction rules from nuScenes maps.

Classes: 0 ``divider``, 1 ``ped_crossing``, 2 ``boundary``. All coordinates are ego-frame metres (x forward,
y left), clipped to the map window (default x in [-30, 30], y in [-15, 15]):

- dividers: every lane divider and centre divider piece intersected with the window box; a divider that
  leaves and re-enters the window becomes several polylines;
- ped crossings: the union of the crossing rectangles intersected with the window, each polygon's exterior
  ring, counter-clockwise, closed (first point == last point);
- boundaries: the road-area contour (exterior and interior rings of the union of the road surfaces)
  intersected with the window, merged and split into separate polylines; exteriors run clockwise, interiors
  counter-clockwise (MapTR's orientation).

Pieces shorter than ``min_length`` (1 m) are dropped, as are crossings smaller than ``min_area``.
"""

from __future__ import annotations

import numpy as np
import shapely
from shapely.geometry import LinearRing, Polygon

from safemap_geo.data.map_gt import WINDOW, clip_polyline, polygon_rings, window_box
from safemap_geo.data.synthroad.scene import Scene

__all__ = ["LINK_OVERLAP", "LINK_TOLERANCE", "extract_gt", "link_instances"]

LINK_TOLERANCE = 0.05  # metres: two frames' pieces of one map element lie on the same line up to rounding
LINK_OVERLAP = 0.5  # metres of shared line that make two frames' pieces one instance


def _crossing_rings(crossings: list[np.ndarray], window, min_area: float) -> list[np.ndarray]:
    if not crossings:
        return []
    win = window_box(window)
    union = shapely.union_all([Polygon(c) for c in crossings]).intersection(win)
    polys = (
        [union]
        if isinstance(union, Polygon)
        else [g for g in getattr(union, "geoms", []) if isinstance(g, Polygon)]
    )
    out = []
    for poly in polys:
        if poly.is_empty or poly.area < min_area:
            continue
        poly = shapely.simplify(poly, 1e-3)
        coords = np.asarray(poly.exterior.coords)
        if not LinearRing(coords).is_ccw:
            coords = coords[::-1]
        coords[-1] = coords[0]
        out.append(coords)
    return out


def extract_gt(
    scene: Scene, window=WINDOW, min_length: float = 1.0, min_area: float = 1.0
) -> tuple[list[np.ndarray], np.ndarray]:
    """Ground-truth map instances of a scene inside the window.

    Args:
        scene: a :class:`~safemap_geo.data.synthroad.scene.Scene` (ego frame).
        window: ``((x_min, x_max), (y_min, y_max))`` metres.
        min_length: pieces shorter than this (m) are dropped.
        min_area: crossings smaller than this (m^2) after clipping are dropped.

    Returns:
        ``pts``: list of K float32 arrays (P_k, 2) in metres (dividers, then crossings, then boundaries);
        ``labels``: (K,) int64 class indices.
    """
    pts: list[np.ndarray] = []
    labels: list[int] = []
    win = window_box(window)
    (x0, x1), (y0, y1) = window
    for d in scene.dividers:
        lo, hi = d.pts.min(axis=0), d.pts.max(axis=0)
        if hi[0] < x0 or lo[0] > x1 or hi[1] < y0 or lo[1] > y1:
            continue
        for piece in clip_polyline(d.pts, win, min_length):
            pts.append(piece)
            labels.append(0)
    for ring in _crossing_rings(scene.crossings, window, min_area):
        pts.append(ring)
        labels.append(1)
    for line in polygon_rings(scene.road_area, window, min_length):
        pts.append(line)
        labels.append(2)
    return [p.astype(np.float32) for p in pts], np.asarray(labels, dtype=np.int64)


def link_instances(
    frames: list[tuple[list[np.ndarray], np.ndarray]], ref_T_frame: list[np.ndarray]
) -> list[np.ndarray]:
    """Instance ids of the GT of several frames of one scene, stable across the frames.

    The frames' pieces are moved into the reference frame; frame 0's pieces get ids 0..K-1; a piece of a
    later frame takes the id of the already labelled piece of its class that it shares the most line with
    (at least ``LINK_OVERLAP`` m within ``LINK_TOLERANCE`` m), greedily by shared length and one piece per id
    and frame, or else a new id. The same map element seen in several frames (a divider, a crossing's outline,
    a stretch of road boundary) thus keeps its id while it stays in the window.

    Args:
        frames: per frame ``(pts, labels)`` as :func:`extract_gt` returns them (frame 0: the reference).
        ref_T_frame: per frame the (4, 4) transform from its ego frame into the reference frame.

    Returns:
        per frame (K_f,) int64 ids.
    """
    if len(frames) != len(ref_T_frame):
        raise ValueError(f"link_instances: {len(frames)} frames but {len(ref_T_frame)} poses")
    known: list[
        tuple[shapely.Geometry, int, int]
    ] = []  # (tolerance buffer in the reference frame, label, id)
    out: list[np.ndarray] = []
    next_id = 0
    for (pts, labels), t in zip(frames, ref_T_frame):
        t = np.asarray(t, dtype=np.float64)
        lines = [shapely.LineString(np.asarray(p, dtype=np.float64) @ t[:2, :2].T + t[:2, 3]) for p in pts]
        ids = np.full(len(lines), -1, dtype=np.int64)
        pairs = [
            (line.intersection(buf).length, k, ident)
            for k, line in enumerate(lines)
            for buf, lab, ident in known
            if lab == int(labels[k])
        ]
        taken: set[int] = set()
        for shared, k, ident in sorted(pairs, key=lambda x: (-x[0], x[1], x[2])):
            if shared >= LINK_OVERLAP and ids[k] < 0 and ident not in taken:
                ids[k] = ident
                taken.add(ident)
        for k in np.flatnonzero(ids < 0):
            ids[k], next_id = next_id, next_id + 1
        known += [(line.buffer(LINK_TOLERANCE), int(lab), int(i)) for line, lab, i in zip(lines, labels, ids)]
        next_id = max(next_id, int(ids.max(initial=-1)) + 1)
        out.append(ids)
    return out
