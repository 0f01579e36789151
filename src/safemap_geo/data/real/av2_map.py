"""The Argoverse 2 map of a log (``map/log_map_archive_*.json``) read with ``json`` only, as map-frame
geometry with 3-D points (the GT moves it into the ego frame with the full pose).

What is read: each lane segment's right and left boundary (in that order, segments in map order) where its
mark type is painted (not NONE / UNKNOWN): a boundary shared by two lanes comes twice, a long line in as many
pieces as segments, as StreamMapNet's ``AV2MapExtractor`` reads them (the clean-up is
:mod:`~safemap_geo.data.map_cleanup`, applied in the ego frame); each pedestrian crossing as the polygon
``edge1 + reversed(edge2)``; each drivable area's ``area_boundary``. Each divider is keyed by its lane
segment's id and side, each crossing by its id (:func:`element_key`).
"""

from __future__ import annotations

import json
from pathlib import Path

import shapely
from shapely.geometry import LineString, Polygon

from safemap_geo.data.map_gt import MapGeometry

__all__ = ["MAP_LAYERS", "NOT_PAINTED", "element_key", "load_av2_map"]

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


def element_key(element_id, side: str = "") -> str:
    """A map element's key: its id, zero-padded when it is a number so that keys sort as the ids do, and
    the boundary side (``right`` / ``left``) of a lane segment."""
    text = str(element_id)
    text = f"{int(text):012d}" if text.isdigit() else text
    return f"{text}:{side}" if side else text


def _painted_boundaries(segments: dict, path: Path) -> tuple[list[LineString], list[str]]:
    """The painted boundaries of the lane segments, right then left of each, in map order, and their keys
    (:func:`element_key` of the segment id and side)."""
    out, keys = [], []
    for key, seg in segments.items():
        for side in ("right", "left"):
            if str(seg.get(f"{side}_lane_mark_type", "NONE")).upper() in NOT_PAINTED:
                continue
            pts = _xyz(seg.get(f"{side}_lane_boundary", []), f"lane segment {seg.get('id')}", path)
            if len(pts) >= 2:
                out.append(LineString(pts))
                keys.append(element_key(seg.get("id", key), side))
    return out, keys


def _areas(rings: list[list[tuple[float, float, float]]], keys: list[str] | None = None):
    """The rings (3-D points) as polygons of non-zero area (repaired after the move to the ego frame); with
    ``keys`` (one per ring) also the keys of the polygons kept."""
    keys = [""] * len(rings) if keys is None else keys
    kept = [(Polygon(r), k) for r, k in zip(rings, keys) if len(r) >= 3]
    kept = [(p, k) for p, k in kept if shapely.make_valid(p).area > 0]
    return [p for p, _ in kept], [k for _, k in kept]


def load_av2_map(log_dir: Path) -> MapGeometry:
    """The log's map (``map/log_map_archive_*.json``) as :class:`MapGeometry` in the city frame, 3-D points.

    Raises:
        ValueError: no map file, invalid JSON, a layer missing (or no lane segments / drivable areas), or
            points without x / y, naming the file.
    """
    path, data = _read_map_json(log_dir)
    crossings, crossing_keys = [], []
    for key, pc in data["pedestrian_crossings"].items():
        e1 = _xyz(pc.get("edge1", []), f"pedestrian crossing {pc.get('id')}", path)
        e2 = _xyz(pc.get("edge2", []), f"pedestrian crossing {pc.get('id')}", path)
        if len(e1) >= 2 and len(e2) >= 2:
            crossings.append(e1 + e2[::-1])
            crossing_keys.append(element_key(pc.get("id", key)))
    drivable = [
        _xyz(da.get("area_boundary", []), f"drivable area {da.get('id')}", path)
        for da in data["drivable_areas"].values()
    ]
    dividers, divider_keys = _painted_boundaries(data["lane_segments"], path)
    crossing_polys, crossing_keys = _areas(crossings, crossing_keys)
    return MapGeometry(
        dividers,
        crossing_polys,
        _areas(drivable)[0],
        divider_keys=divider_keys,
        crossing_keys=crossing_keys,
    )
