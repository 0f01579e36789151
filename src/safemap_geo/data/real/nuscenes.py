"""nuScenes v1.0 read from its own files (``json`` only, no nuscenes-devkit) with ego-frame map GT.

Layout (``root``)::

    <root>/v1.0-trainval/ (or v1.0-mini/)  scene.json sample.json sample_data.json calibrated_sensor.json
                                           ego_pose.json sensor.json log.json (+ the other tables, unused)
    <root>/samples/CAM_FRONT/*.jpg ...     the key-frame images
    <root>/samples/LIDAR_TOP/*.pcd.bin     the key-frame LiDAR sweeps (read with ``lidar_depth``)
    <root>/maps/expansion/<location>.json  the map expansion, version >= 1.3 (a separate download)

A sample is a key frame of a scene of the split: the official scene lists
(``resources/nuscenes_splits.json``) or, with ``split_scheme="disjoint"``, StreamMapNet's geographically
disjoint ``train`` / ``val`` lists (``resources/nuscenes_splits_disjoint.json``, :mod:`.splits`);
the six cameras in MapTR's order (CAM_FRONT, CAM_FRONT_RIGHT, CAM_FRONT_LEFT, CAM_BACK, CAM_BACK_LEFT,
CAM_BACK_RIGHT), each camera's ``ego_T_cam`` composed through its own ``sample_data`` ego pose into the key
frame's ego frame: ``inv(E_key) @ E_cam @ C_cam`` (quaternions w, x, y, z). ``E_key`` is the LIDAR_TOP key
frame's ego pose when the root has one (as MapTR and StreamMapNet use), else CAM_FRONT's. The GT comes from
the map expansion at ``E_key`` (:mod:`~safemap_geo.data.map_gt`: lane + road dividers, ped crossings, the
outline of road segments + lanes). A record names the key frame's LIDAR_TOP file and its ``ego_T_lidar``
(``inv(E_key) @ E_lidar @ C_lidar``) where the root has one; with ``lidar_depth`` every sample must have a
whole one (the depth targets, :mod:`~safemap_geo.data.real.lidar`).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from safemap_geo.data.map_gt import WINDOW, MapGeometry, map_instances, pose_2d, pose_matrix_2d
from safemap_geo.data.real.base import (
    BadSample,
    Drops,
    RealDataModule,
    RealDataset,
    index_key,
    load_or_build_index,
    pose_matrix,
    progress,
    require_samples,
)
from safemap_geo.data.real.images import check_jpeg
from safemap_geo.data.real.instance_ids import source_keys, with_ids
from safemap_geo.data.real.lidar import check_lidar_file
from safemap_geo.data.real.nuscenes_map import MAP_VERSION, load_map_expansion, read_json
from safemap_geo.data.real.splits import check_split_scheme, split_lists

__all__ = [
    "CAMERAS",
    "MAP_VERSION",
    "NuScenes",
    "NuScenesDataModule",
    "build_nuscenes_index",
    "load_map_expansion",
    "official_splits",
    "pose_matrix",
    "scheme_splits",
]

CAMERAS: tuple[str, ...] = (
    "CAM_FRONT",
    "CAM_FRONT_RIGHT",
    "CAM_FRONT_LEFT",
    "CAM_BACK",
    "CAM_BACK_LEFT",
    "CAM_BACK_RIGHT",
)
TABLES: tuple[str, ...] = ("scene", "sample", "sample_data", "calibrated_sensor", "ego_pose", "sensor", "log")
VERSIONS: tuple[str, ...] = ("v1.0-trainval", "v1.0-mini", "v1.0-test")


def official_splits() -> dict[str, tuple[str, ...]]:
    """The official scene lists: ``train`` (700), ``val`` (150), ``test`` (150), ``mini_train`` (8),
    ``mini_val`` (2)."""
    return split_lists("nuscenes", "official")


def scheme_splits(split_scheme: str = "official") -> dict[str, tuple[str, ...]]:
    """The scene lists of a split scheme: :func:`official_splits`, or for ``disjoint`` StreamMapNet's
    ``train`` (698) and ``val`` (148) (:mod:`~safemap_geo.data.real.splits`)."""
    return split_lists("nuscenes", check_split_scheme(split_scheme))


def _version_dir(root: Path, version: str) -> Path:
    if version not in VERSIONS:
        raise ValueError(f"nuScenes: unknown version {version!r}; valid versions are {list(VERSIONS)}")
    path = root / version
    if not path.is_dir():
        raise ValueError(f"nuScenes: {path} is not a directory (data.root must hold {version}/, the tables)")
    return path


def load_tables(root: Path, version: str) -> dict[str, dict[str, dict]]:
    """The tables this loader reads, each as ``token -> record``."""
    vdir = _version_dir(root, version)
    return {name: {r["token"]: r for r in read_json(vdir / f"{name}.json")} for name in TABLES}


def _split_scenes(split: str, split_scheme: str = "official") -> tuple[str, ...]:
    splits = scheme_splits(split_scheme)
    if split not in splits:
        valid = f"valid splits are {sorted(splits)}"
        raise ValueError(f"nuScenes: unknown split {split!r} for split_scheme {split_scheme!r}; {valid}")
    return splits[split]


def _check_cameras(tables: dict, cameras: Sequence[str], where: Path) -> None:
    sensors = tables["sensor"]
    known = sorted(r["channel"] for r in sensors.values() if r.get("modality") == "camera")
    unknown = [c for c in cameras if c not in known]
    if unknown:
        raise ValueError(f"nuScenes: unknown camera {unknown[0]!r}; the cameras of {where} are {known}")


def _key_frames(tables: dict) -> tuple[dict[str, dict[str, dict]], dict[str, str]]:
    """``(sample token -> channel -> key-frame sample_data, sample token -> the first dangling token)``: a
    key frame whose ``calibrated_sensor`` (or that row's ``sensor``) is not in the tables is named by the
    second map."""
    calib, sensors = tables["calibrated_sensor"], tables["sensor"]
    frames: dict[str, dict[str, dict]] = {}
    dangling: dict[str, str] = {}
    for sd in tables["sample_data"].values():
        if not sd.get("is_key_frame"):
            continue
        cs = calib.get(sd.get("calibrated_sensor_token"))
        if cs is None or cs.get("sensor_token") not in sensors:
            what = (
                f"calibrated_sensor token {sd.get('calibrated_sensor_token')!r}"
                if cs is None
                else f"sensor token {cs.get('sensor_token')!r} (through calibrated_sensor {cs['token']})"
            )
            dangling.setdefault(sd["sample_token"], f"sample_data {sd['token']} refers to unknown {what}")
            continue
        frames.setdefault(sd["sample_token"], {})[sensors[cs["sensor_token"]]["channel"]] = sd
    return frames, dangling


def _scene_samples(tables: dict, scene: dict, drops: Drops) -> list[dict]:
    """The sample rows of a scene in order (``first_sample_token`` then ``next``)."""
    token = scene.get("first_sample_token") or ""
    if not token:
        drops.add(BadSample("empty_scene", f"nuScenes: scene {scene['name']} has no samples"))
        return []
    out = []
    while token:
        sample = tables["sample"].get(token)
        if sample is None:
            raise ValueError(f"nuScenes: scene {scene['name']} refers to unknown sample token {token!r}")
        out.append(sample)
        token = sample.get("next") or ""
    return out


def build_nuscenes_index(
    root: str | os.PathLike,
    version: str,
    split: str,
    cameras: Sequence[str] = CAMERAS,
    window=WINDOW,
    skip_missing: bool = False,
    split_scheme: str = "official",
    lidar_depth: bool = False,
) -> dict:
    """Scan a nuScenes root: one record per key frame of the split's scenes (of ``split_scheme``; see
    :mod:`safemap_geo.data.real.base`); with ``lidar_depth`` each must have a whole LIDAR_TOP file.

    Raises:
        ValueError: an unknown split or camera, a missing table or map expansion, a dangling token, a
            missing or corrupt image or LiDAR file, a scene without samples (each named), a root with none of
            the split's scenes; with ``skip_missing`` images, LiDAR files, ego-pose / calibration tokens and
            empty scenes drop the sample (or scene) and are counted in ``dropped`` instead.
    """
    root = Path(root)
    names = set(_split_scenes(split, split_scheme))
    tables = load_tables(root, version)
    _check_cameras(tables, cameras, root / version)
    frames, dangling = _key_frames(tables)
    chosen = sorted((s for s in tables["scene"].values() if s["name"] in names), key=lambda s: s["name"])
    if not chosen:
        raise ValueError(
            f"nuScenes: {root / version} holds none of the {len(names)} scenes of split {split!r} "
            f"({split_scheme} scheme)"
        )
    drops, samples, maps = Drops(skip_missing), [], {}
    for scene in progress(chosen, f"nuScenes {version} {split}"):
        logrec = tables["log"].get(scene["log_token"])
        if logrec is None:
            raise ValueError(
                f"nuScenes: scene {scene['name']} refers to unknown log token {scene['log_token']!r}"
            )
        location = logrec["location"]
        if location not in maps:
            maps[location] = load_map_expansion(root, location)
        records = []
        for sample in _scene_samples(tables, scene, drops):
            token = sample["token"]
            try:
                own = frames.get(token, {})
                rec = _record(root, sample, scene, own, dangling.get(token), cameras, tables)
                rec["lidar"] = _lidar(root, sample, own, tables, rec, lidar_depth)
                records.append(_with_gt(rec, maps[location], window))
            except BadSample as e:
                drops.add(e)
        samples += with_ids(records)
    require_samples(samples, drops, f"nuScenes {version} {split}")
    return {
        "format": "nuscenes",
        "version": version,
        "split": split,
        "cameras": list(cameras),
        "samples": samples,
        **drops.record(),
    }


def _ego_pose(poses: dict, sd: dict) -> np.ndarray:
    rec = poses.get(sd["ego_pose_token"])
    if rec is None:
        raise BadSample(
            "dangling_token",
            f"nuScenes: sample_data {sd['token']} refers to unknown ego_pose token {sd['ego_pose_token']!r}",
        )
    return pose_matrix(rec["rotation"], rec["translation"])


def _record(
    root: Path,
    sample: dict,
    scene: dict,
    frames: dict[str, dict],
    dangling: str | None,
    cameras: Sequence[str],
    tables: dict,
) -> dict:
    """A sample's record without GT (``city_T_key`` kept for it); BadSample when a file or token is bad."""
    missing = [c for c in cameras if c not in frames]
    if missing:
        if dangling is not None:
            raise BadSample("dangling_token", f"nuScenes: sample {sample['token']}: {dangling}")
        raise BadSample(
            "missing_camera", f"nuScenes: sample {sample['token']} has no key-frame {missing[0]} image"
        )
    calib, poses = tables["calibrated_sensor"], tables["ego_pose"]
    city_T_key = _ego_pose(poses, frames.get("LIDAR_TOP", frames[cameras[0]]))
    key_T_city = np.linalg.inv(city_T_key)
    cams = []
    for c in cameras:
        sd = frames[c]
        path = root / sd["filename"]
        problem = check_jpeg(path)
        if problem is not None:
            raise BadSample(
                f"{problem}_image", f"nuScenes: sample {sample['token']}: image {path} is {problem}"
            )
        cs = calib[sd["calibrated_sensor_token"]]
        ego_T_cam = key_T_city @ _ego_pose(poses, sd) @ pose_matrix(cs["rotation"], cs["translation"])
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
    return {
        "token": sample["token"],
        "scene": scene["name"],
        "timestamp": int(sample["timestamp"]),
        "cameras": cams,
        "city_T_key": city_T_key,
    }


def _lidar(root: Path, sample: dict, frames: dict[str, dict], tables: dict, rec: dict, required: bool):
    """The record's ``lidar`` entry (``file``, ``ego_T_lidar`` into the key frame's ego frame), None without
    a LIDAR_TOP key frame; BadSample when ``required`` and the sweep or its file is missing or corrupt."""
    sd = frames.get("LIDAR_TOP")
    path = None if sd is None else root / sd["filename"]
    problem = None if not required else "missing" if path is None else check_lidar_file(path, "nuscenes")
    if problem is not None:
        what = "no key-frame LIDAR_TOP sweep" if path is None else f"LiDAR file {path} is {problem}"
        raise BadSample(f"{problem}_lidar", f"nuScenes: sample {sample['token']}: {what}")
    if sd is None:
        return None
    cs = tables["calibrated_sensor"][sd["calibrated_sensor_token"]]
    E = np.linalg.inv(rec["city_T_key"]) @ _ego_pose(tables["ego_pose"], sd)
    E = E @ pose_matrix(cs["rotation"], cs["translation"])
    return {"file": sd["filename"], "ego_T_lidar": E.tolist()}


def _with_gt(rec: dict, geometry: MapGeometry, window) -> dict:
    """The record with its GT (nuScenes' rules: yaw-only pose, merged crossings), the GT's map keys and
    ``city_T_ego``, the yaw-only pose the GT is extracted at (the ego motion between frames)."""
    city_T_key = rec.pop("city_T_key")
    gt_pts, gt_labels = map_instances(geometry, city_T_key, window)
    keys = source_keys(geometry, city_T_key, gt_pts, gt_labels, window)
    planar = pose_matrix_2d(*pose_2d(city_T_key))
    return {
        **rec,
        "city_T_ego": planar.tolist(),
        "gt_pts": [p.tolist() for p in gt_pts],
        "gt_labels": gt_labels.tolist(),
        "gt_keys": keys,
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
        split: ``train``, ``val``, ``test``, ``mini_train`` or ``mini_val`` (official scene lists); with
            ``split_scheme="disjoint"`` ``train`` or ``val`` (StreamMapNet's lists).
        version: ``v1.0-trainval``, ``v1.0-mini`` or ``v1.0-test``.
        image_size: (H, W) of the returned images.
        cameras: camera channels in rig order.
        cache_dir: where the index is kept (None: rebuilt for every data set).
        skip_missing: drop (and count) samples with missing / corrupt images or dangling tokens instead of
            raising; a view that fails to decode later is marked missing.
        size: first N samples only.
        window: the GT window.
        split_scheme: ``official`` or ``disjoint`` (:mod:`~safemap_geo.data.real.splits`).
        sequence: ``{frames: T}``: items with their scene's previous ``T`` key frames
            (:mod:`~safemap_geo.data.real.sequence`); None: single frames.
        lidar_depth: items carry ``depth`` targets from the key frame's LIDAR_TOP points.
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
        split_scheme: str = "official",
        sequence: Mapping[str, Any] | None = None,
        lidar_depth: bool = False,
    ) -> None:
        root = Path(root).expanduser()
        cameras, lidar = tuple(str(c) for c in cameras), bool(lidar_depth)
        _split_scenes(split, split_scheme)
        args = (root, version, split, cameras, window, skip_missing, split_scheme, lidar)
        extra = {"version": version, "lidar_depth": lidar}
        index = load_or_build_index(
            cache_dir,
            index_key("nuscenes", root, split, cameras, window, skip_missing, split_scheme, **extra),
            _index_sources(root, version),
            lambda: build_nuscenes_index(*args),
        )
        kw = {"skip_missing": skip_missing, "size": size, "sequence": sequence, "lidar_depth": lidar}
        super().__init__(root, index, image_size, pad=False, **kw)


class NuScenesDataModule(RealDataModule):
    """nuScenes splits as train / val / test loaders (``conf/data/nuscenes.yaml``).

    Args:
        root: the nuScenes root.
        version: ``v1.0-trainval``, ``v1.0-mini`` or ``v1.0-test``.
        **kwargs: :class:`~safemap_geo.data.real.base.RealDataModule` options; the splits are split names
            of the scheme (official: ``train``, ``val``, ``mini_train``, ...; disjoint: ``train``, ``val``).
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
