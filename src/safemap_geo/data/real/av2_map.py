"""The Argoverse 2 map of a log (``map/log_map_archive_*.json``) read with ``json`` only, as map-frame
geometry with 3-D points (the GT moves it into the ego frame with the full pose).

What is read: each lane segment's right and left boundary (in that order, segments in map order) where its
mark type is painted (not NONE / UNKNOWN): a boundary shared by two lanes comes twice, a long line in as many
pieces as segments, as StreamMapNet's ``AV2MapExtractor`` reads them (the clean-up is
:mod:`~safemap_geo.data.map_cleanup`, applied in the ego frame); each pedestrian crossing as the polygon
``edge1 + reversed(edge2)``; each drivable area's ``area_boundary``.
"""

from __future__ import annotations

import json
from pathlib import Path

import shapely
from shapely.geometry import LineString, Polygon

from safemap_geo.data.map_gt import MapGeometry

__all__ = ["MAP_LAYERS", "NOT_PAINTED", "load_av2_map"]

NOT_PAINTED = ("NONE", "UNKNOWN")
MAP_LAYERS = ("lane_segments", "pedestrian_crossings", "drivable_areas")


def _xyz(points: list[dict], what: str, path: Path) -> list[tuple[float, float, float]]:
    """Map points ``{x, y, z}`` (city frame, metres; z 0 where absent)."""
    try:
        return [(float(p["x"]), float(p["y"]), float(p.get("z", 0.0))) for p in points]
    except (KeyError, TypeError, ValueError, AttributeError):
        raise ValueError(f"Argoverse 2 map {path}: {what} has points without x / y") from None


def _read_map_json(log_dir: Path) -> tuple[Path, dict]:
    found = sorted((log_dir / "map").glob("log_map_archive_*.json"))
    if not found:
        raise ValueError(f"Argoverse 2: no map/log_map_archive_*.json in {log_dir}")
    path = found[0]
    try:
        data = json.loads(path.read_text())
    except ValueError as e:
        raise ValueError(f"Argoverse 2 map {path} is not valid JSON ({e})") from None
    if not isinstance(data, dict):
        raise ValueError(f"Argoverse 2 map {path} is not a JSON object")
    missing = [k for k in MAP_LAYERS if not isinstance(data.get(k), dict)]
    if missing:
        raise ValueError(
            f"Argoverse 2 map {path} has no {missing[0]} (an Argoverse 2 map has {list(MAP_LAYERS)})"
        )
    for layer in ("lane_segments", "drivable_areas"):
        if not data[layer]:
            raise ValueError(f"Argoverse 2 map {path}: {layer} is empty")
    return path, data


def _painted_boundaries(segments: dict, path: Path) -> list[LineString]:
    """The painted boundaries of the lane segments, right then left of each, in map order."""
    out = []
    for seg in segments.values():
        for side in ("right", "left"):
            if str(seg.get(f"{side}_lane_mark_type", "NONE")).upper() in NOT_PAINTED:
                continue
            pts = _xyz(seg.get(f"{side}_lane_boundary", []), f"lane segment {seg.get('id')}", path)
            if len(pts) >= 2:
                out.append(LineString(pts))
    return out


def _areas(rings: list[list[tuple[float, float, float]]]) -> list[Polygon]:
    """The rings (3-D points) as polygons of non-zero area (repaired after the move to the ego frame)."""
    polys = [Polygon(r) for r in rings if len(r) >= 3]
    return [p for p in polys if shapely.make_valid(p).area > 0]


def load_av2_map(log_dir: Path) -> MapGeometry:
    """The log's map (``map/log_map_archive_*.json``) as :class:`MapGeometry` in the city frame, 3-D points.

    Raises:
        ValueError: no map file, invalid JSON, a layer missing (or no lane segments / drivable areas), or
            points without x / y, naming the file.
    """
    path, data = _read_map_json(log_dir)
    crossings = []
    for pc in data["pedestrian_crossings"].values():
        e1 = _xyz(pc.get("edge1", []), f"pedestrian crossing {pc.get('id')}", path)
        e2 = _xyz(pc.get("edge2", []), f"pedestrian crossing {pc.get('id')}", path)
        if len(e1) >= 2 and len(e2) >= 2:
            crossings.append(e1 + e2[::-1])
    drivable = [
        _xyz(da.get("area_boundary", []), f"drivable area {da.get('id')}", path)
        for da in data["drivable_areas"].values()
    ]
    return MapGeometry(_painted_boundaries(data["lane_segments"], path), _areas(crossings), _areas(drivable))
