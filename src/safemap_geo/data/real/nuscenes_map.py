"""The nuScenes map expansion (``maps/expansion/<location>.json``, v1.3 or newer) read with ``json`` only:
lane and road dividers, pedestrian crossings, and the road segments and lanes whose union is the drivable
area, as map-frame :class:`~safemap_geo.data.map_gt.MapGeometry`; each divider keyed by its
``lane_divider`` / ``road_divider`` record token, each crossing by its ``ped_crossing`` token."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from shapely.geometry import LineString, Polygon

from safemap_geo.data.map_gt import MapGeometry

__all__ = ["MAP_VERSION", "load_map_expansion", "map_version", "read_json"]

MAP_VERSION: tuple[int, int] = (1, 3)


def read_json(path: Path) -> Any:
    """A nuScenes JSON file; ValueError naming it when it is missing or not JSON."""
    if not path.is_file():
        raise ValueError(f"nuScenes: missing file {path}")
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except ValueError as e:
        raise ValueError(f"nuScenes: {path} is not valid JSON ({e})") from None


def map_version(text: str) -> tuple[int, ...]:
    """A map expansion's version as integers (``"1.3"`` -> ``(1, 3)``); ``(0,)`` when it is not one."""
    try:
        return tuple(int(p) for p in str(text).split("."))
    except ValueError:
        return (0,)


def load_map_expansion(root: Path, location: str) -> MapGeometry:
    """The map expansion of ``location`` as :class:`MapGeometry` (dividers, crossings, road segments + lanes).

    Raises:
        ValueError: the file is missing (naming it and the version required), older than v1.3, or refers
            to a token it does not define.
    """
    path = root / "maps" / "expansion" / f"{location}.json"
    need = ".".join(map(str, MAP_VERSION))
    if not path.is_file():
        raise ValueError(
            f"nuScenes map expansion missing: {path} (the map expansion v{need} or newer is a separate "
            f"download from nuscenes.org; unzip it so that maps/expansion/{location}.json exists)"
        )
    data = read_json(path)
    version = str(data.get("version", "unknown"))
    if map_version(version) < MAP_VERSION:
        raise ValueError(f"nuScenes map expansion {path} has version {version}; v{need} or newer is required")
    nodes = {n["token"]: (float(n["x"]), float(n["y"])) for n in data.get("node", [])}

    def pts(tokens: list[str], what: str) -> list[tuple[float, float]]:
        missing = [t for t in tokens if t not in nodes]
        if missing:
            raise ValueError(
                f"nuScenes map expansion {path}: {what} refers to unknown node token {missing[0]!r}"
            )
        return [nodes[t] for t in tokens]

    lines = {r["token"]: r for r in data.get("line", [])}
    polygons = {r["token"]: r for r in data.get("polygon", [])}

    def line(token: str, layer: str) -> LineString:
        if token not in lines:
            raise ValueError(f"nuScenes map expansion {path}: {layer} refers to unknown line token {token!r}")
        return LineString(pts(lines[token]["node_tokens"], f"line {token}"))

    def polygon(token: str, layer: str) -> Polygon:
        if token not in polygons:
            raise ValueError(
                f"nuScenes map expansion {path}: {layer} refers to unknown polygon token {token!r}"
            )
        rec = polygons[token]
        holes = [pts(h["node_tokens"], f"polygon {token}") for h in rec.get("holes", [])]
        return Polygon(pts(rec["exterior_node_tokens"], f"polygon {token}"), holes)

    dividers = [
        (line(r["line_token"], layer), str(r["token"]))
        for layer in ("lane_divider", "road_divider")
        for r in data.get(layer, [])
    ]
    crossings = [
        (polygon(r["polygon_token"], "ped_crossing"), str(r["token"])) for r in data.get("ped_crossing", [])
    ]
    drivable = [
        polygon(r["polygon_token"], layer)
        for layer in ("road_segment", "lane")
        for r in data.get(layer, [])
        if r.get("polygon_token")
    ]
    dividers = [(g, k) for g, k in dividers if g.length > 0]
    crossings = [(g, k) for g, k in crossings if g.area > 0]
    return MapGeometry(
        [g for g, _ in dividers],
        [g for g, _ in crossings],
        [g for g in drivable if g.area > 0],
        divider_keys=[k for _, k in dividers],
        crossing_keys=[k for _, k in crossings],
    )
