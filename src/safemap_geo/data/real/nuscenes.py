"""nuScenes v1.0 read from its own files (``json`` only, no nuscenes-devkit) with ego-frame map GT.

Layout (``root``)::

    <root>/v1.0-trainval/ (or v1.0-mini/)  scene.json sample.json sample_data.json calibrated_sensor.json
                                           ego_pose.json sensor.json log.json (+ the other tables, unused)
    <root>/samples/CAM_FRONT/*.jpg ...     the key-frame images
    <root>/maps/expansion/<location>.json  the map expansion, version >= 1.3 (a separate download)

A sample is a key frame of a scene of the split (official scene lists, ``resources/nuscenes_splits.json``):
the six cameras in MapTR's order (CAM_FRONT, CAM_FRONT_RIGHT, CAM_FRONT_LEFT, CAM_BACK, CAM_BACK_LEFT,
CAM_BACK_RIGHT), each camera's ``ego_T_cam`` composed through its own ``sample_data`` ego pose into the key
frame's ego frame: ``inv(E_key) @ E_cam @ C_cam`` (quaternions w, x, y, z). ``E_key`` is the LIDAR_TOP key
frame's ego pose when the root has one (as MapTR and StreamMapNet use), else CAM_FRONT's. The GT comes from
the map expansion at ``E_key`` (:mod:`~safemap_geo.data.map_gt`: lane + road dividers, ped crossings, the
outline of road segments + lanes).
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Sequence
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from shapely.geometry import LineString, Polygon

from safemap_geo.data.map_gt import WINDOW, MapGeometry, map_instances
from safemap_geo.data.real.base import (
    RealDataModule,
    RealDataset,
    check_jpeg,
    load_or_build_index,
    pose_matrix,
    progress,
)

__all__ = [
    "CAMERAS",
    "MAP_VERSION",
    "NuScenes",
    "NuScenesDataModule",
    "build_nuscenes_index",
    "load_map_expansion",
    "official_splits",
    "pose_matrix",
]

log = logging.getLogger(__name__)
CAMERAS: tuple[str, ...] = (
    "CAM_FRONT",
    "CAM_FRONT_RIGHT",
    "CAM_FRONT_LEFT",
    "CAM_BACK",
    "CAM_BACK_LEFT",
    "CAM_BACK_RIGHT",
)
TABLES: tuple[str, ...] = ("scene", "sample", "sample_data", "calibrated_sensor", "ego_pose", "sensor", "log")
MAP_VERSION: tuple[int, int] = (1, 3)
VERSIONS: tuple[str, ...] = ("v1.0-trainval", "v1.0-mini", "v1.0-test")


@lru_cache(maxsize=1)
def official_splits() -> dict[str, tuple[str, ...]]:
    """The official scene lists: ``train`` (700), ``val`` (150), ``test`` (150), ``mini_train`` (8),
    ``mini_val`` (2)."""
    text = resources.files("safemap_geo.data").joinpath("resources/nuscenes_splits.json").read_text()
    return {k: tuple(v) for k, v in json.loads(text).items() if isinstance(v, list)}


def _read_json(path: Path) -> Any:
    if not path.is_file():
        raise ValueError(f"nuScenes: missing file {path}")
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except ValueError as e:
        raise ValueError(f"nuScenes: {path} is not valid JSON ({e})") from None


def _version_dir(root: Path, version: str) -> Path:
    if version not in VERSIONS:
        raise ValueError(f"nuScenes: unknown version {version!r}; valid versions are {list(VERSIONS)}")
    path = root / version
    if not path.is_dir():
        raise ValueError(
            f"nuScenes: {path} is not a directory (data.root must hold {version}/ with the tables)"
        )
    return path


def load_tables(root: Path, version: str) -> dict[str, dict[str, dict]]:
    """The tables this loader reads, each as ``token -> record``."""
    vdir = _version_dir(root, version)
    return {name: {r["token"]: r for r in _read_json(vdir / f"{name}.json")} for name in TABLES}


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
    data = _read_json(path)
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
        line(r["line_token"], layer)
        for layer in ("lane_divider", "road_divider")
        for r in data.get(layer, [])
    ]
    crossings = [polygon(r["polygon_token"], "ped_crossing") for r in data.get("ped_crossing", [])]
    drivable = [
        polygon(r["polygon_token"], layer)
        for layer in ("road_segment", "lane")
        for r in data.get(layer, [])
        if r.get("polygon_token")
    ]
    return MapGeometry(
        [g for g in dividers if g.length > 0],
        [g for g in crossings if g.area > 0],
        [g for g in drivable if g.area > 0],
    )


def _split_scenes(split: str) -> tuple[str, ...]:
    splits = official_splits()
    if split not in splits:
        raise ValueError(f"nuScenes: unknown split {split!r}; valid splits are {sorted(splits)}")
    return splits[split]


def build_nuscenes_index(
    root: str | os.PathLike,
    version: str,
    split: str,
    cameras: Sequence[str] = CAMERAS,
    window=WINDOW,
    skip_missing: bool = False,
) -> dict:
    """Scan a nuScenes root: one record per key frame of the split's scenes (see
    :mod:`safemap_geo.data.real.base`).

    Raises:
        ValueError: an unknown split or camera, a missing table or map expansion, a dangling token, a
            missing or corrupt image (each named); with ``skip_missing`` the last three drop the sample and
            are counted in ``dropped`` instead.
    """
    root = Path(root)
    scenes = set(_split_scenes(split))
    tables = load_tables(root, version)
    channels = {r["channel"]: tok for tok, r in tables["sensor"].items()}
    unknown = [
        c for c in cameras if c not in channels or tables["sensor"][channels[c]].get("modality") != "camera"
    ]
    if unknown:
        known = sorted(c for c, t in channels.items() if tables["sensor"][t].get("modality") == "camera")
        raise ValueError(
            f"nuScenes: unknown camera {unknown[0]!r}; the cameras of {root / version} are {known}"
        )
    calib, poses = tables["calibrated_sensor"], tables["ego_pose"]
    channel_of = {
        tok: tables["sensor"][r["sensor_token"]]["channel"]
        for tok, r in calib.items()
        if r.get("sensor_token") in tables["sensor"]
    }
    key_frames: dict[str, dict[str, dict]] = {}  # sample token -> channel -> sample_data
    for sd in tables["sample_data"].values():
        if sd.get("is_key_frame") and sd.get("calibrated_sensor_token") in channel_of:
            key_frames.setdefault(sd["sample_token"], {})[channel_of[sd["calibrated_sensor_token"]]] = sd
    dropped: dict[str, int] = {}
    samples: list[dict] = []
    maps: dict[str, MapGeometry] = {}
    chosen = sorted((s for s in tables["scene"].values() if s["name"] in scenes), key=lambda s: s["name"])
    for scene in progress(chosen, f"nuScenes {version} {split}"):
        logrec = tables["log"].get(scene["log_token"])
        if logrec is None:
            raise ValueError(
                f"nuScenes: scene {scene['name']} refers to unknown log token {scene['log_token']!r}"
            )
        location = logrec["location"]
        if location not in maps:
            maps[location] = load_map_expansion(root, location)
        token = scene["first_sample_token"]
        while token:
            sample = tables["sample"].get(token)
            if sample is None:
                raise ValueError(f"nuScenes: scene {scene['name']} refers to unknown sample token {token!r}")
            try:
                samples.append(
                    _record(
                        root,
                        sample,
                        scene,
                        key_frames.get(token, {}),
                        cameras,
                        calib,
                        poses,
                        maps[location],
                        window,
                    )
                )
            except _BadSample as e:
                if not skip_missing:
                    raise ValueError(str(e)) from None
                dropped[e.reason] = dropped.get(e.reason, 0) + 1
                log.warning("nuScenes: sample %s dropped: %s", token, e)
            token = sample.get("next") or ""
    if dropped:
        log.warning("nuScenes %s %s: %d samples dropped (%s)", version, split, sum(dropped.values()), dropped)
    return {
        "format": "nuscenes",
        "version": version,
        "split": split,
        "cameras": list(cameras),
        "samples": samples,
        "dropped": dropped,
    }


class _BadSample(Exception):
    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


def _record(
    root: Path,
    sample: dict,
    scene: dict,
    frames: dict[str, dict],
    cameras: Sequence[str],
    calib: dict,
    poses: dict,
    geometry: MapGeometry,
    window,
) -> dict:
    def pose(sd: dict) -> np.ndarray:
        rec = poses.get(sd["ego_pose_token"])
        if rec is None:
            raise _BadSample(
                "dangling_token",
                f"nuScenes: sample_data {sd['token']} refers to unknown ego_pose "
                f"token {sd['ego_pose_token']!r}",
            )
        return pose_matrix(rec["rotation"], rec["translation"])

    missing = [c for c in cameras if c not in frames]
    if missing:
        raise _BadSample(
            "missing_camera", f"nuScenes: sample {sample['token']} has no key-frame {missing[0]} image"
        )
    key_sd = frames.get("LIDAR_TOP", frames[cameras[0]])
    city_T_key = pose(key_sd)
    key_T_city = np.linalg.inv(city_T_key)
    cams = []
    for c in cameras:
        sd = frames[c]
        path = root / sd["filename"]
        problem = check_jpeg(path)
        if problem is not None:
            raise _BadSample(
                f"{problem}_image", f"nuScenes: sample {sample['token']}: image {path} is {problem}"
            )
        cs = calib[sd["calibrated_sensor_token"]]
        ego_T_cam = key_T_city @ pose(sd) @ pose_matrix(cs["rotation"], cs["translation"])
        K = np.asarray(cs["camera_intrinsic"], dtype=np.float64)
        if K.shape != (3, 3) or not np.isfinite(K).all():
            raise ValueError(f"nuScenes: calibrated_sensor {cs['token']} has no 3x3 camera_intrinsic")
        cams.append(
            {
                "file": sd["filename"],
                "width": int(sd["width"]),
                "height": int(sd["height"]),
                "K": K.tolist(),
                "ego_T_cam": ego_T_cam.tolist(),
            }
        )
    gt_pts, gt_labels = map_instances(geometry, city_T_key, window)
    return {
        "token": sample["token"],
        "scene": scene["name"],
        "timestamp": int(sample["timestamp"]),
        "cameras": cams,
        "gt_pts": [p.tolist() for p in gt_pts],
        "gt_labels": gt_labels.tolist(),
    }


def _index_sources(root: Path, version: str) -> list[Path]:
    vdir = _version_dir(root, version)
    files = [vdir / f"{name}.json" for name in TABLES]
    for f in files:
        if not f.is_file():
            raise ValueError(f"nuScenes: missing file {f}")
    expansion = root / "maps" / "expansion"
    return files + (sorted(expansion.glob("*.json")) if expansion.is_dir() else [])


class NuScenes(RealDataset):
    """The key frames of one split of a nuScenes root (module docstring), as SynthRoad-style items.

    Args:
        root: the nuScenes root.
        split: ``train``, ``val``, ``test``, ``mini_train`` or ``mini_val`` (official scene lists).
        version: ``v1.0-trainval``, ``v1.0-mini`` or ``v1.0-test``.
        image_size: (H, W) of the returned images.
        cameras: camera channels in rig order.
        cache_dir: where the index is kept (None: rebuilt for every data set).
        skip_missing: drop (and count) samples with missing / corrupt images or dangling tokens instead of
            raising; a view that fails to decode later is marked missing.
        size: first N samples only.
        window: the GT window.
    """

    check_split = staticmethod(_split_scenes)

    def __init__(
        self,
        root: str | os.PathLike,
        split: str,
        version: str = "v1.0-trainval",
        image_size: Sequence[int] = (128, 352),
        cameras: Sequence[str] = CAMERAS,
        cache_dir: str | os.PathLike | None = None,
        skip_missing: bool = False,
        size: int | None = None,
        window=WINDOW,
    ) -> None:
        root = Path(root).expanduser()
        cameras = tuple(str(c) for c in cameras)
        _split_scenes(split)
        key = {
            "format": "nuscenes",
            "root": str(root.resolve()),
            "version": version,
            "split": split,
            "cameras": list(cameras),
            "window": [list(w) for w in window],
            "skip_missing": bool(skip_missing),
        }
        index = load_or_build_index(
            cache_dir,
            key,
            _index_sources(root, version),
            lambda: build_nuscenes_index(root, version, split, cameras, window, skip_missing),
        )
        super().__init__(root, index, image_size, pad=False, skip_missing=skip_missing, size=size)


class NuScenesDataModule(RealDataModule):
    """nuScenes splits as train / val / test loaders (``conf/data/nuscenes.yaml``).

    Args:
        root: the nuScenes root.
        version: ``v1.0-trainval``, ``v1.0-mini`` or ``v1.0-test``.
        **kwargs: :class:`~safemap_geo.data.real.base.RealDataModule` options; the splits are official split
            names (``train``, ``val``, ``mini_train``, ...).
    """

    dataset_class = NuScenes
    layout = "the nuScenes root (holding v1.0-*/, samples/ and maps/expansion/)"

    def __init__(
        self,
        root: str,
        version: str = "v1.0-trainval",
        train_split: str = "train",
        val_split: str = "val",
        test_split: str = "val",
        **kwargs: Any,
    ) -> None:
        super().__init__(root, train_split, val_split, test_split, version=str(version), **kwargs)
