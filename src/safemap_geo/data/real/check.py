"""What a data root lacks, before anything is read: the layout the nuScenes and Argoverse 2 readers expect
(docs/datasets.md), checked file by file, each problem one line that names the path and what to do.

Only the layout and small files are read (nuScenes' ``log`` / ``scene`` tables and each map expansion's
version; AV2's directory tree), so a full root is checked in seconds.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

__all__ = ["check_av2_root", "check_nuscenes_root"]

#: what to do about a root without LiDAR files when depth targets are asked for
_NO_LIDAR = "the depth targets read them; data.lidar_depth=false reads none"


def _json(path: Path, problems: list[str]):
    """The JSON of ``path``, or None with a line in ``problems``."""
    if not path.is_file():
        problems.append(f"missing file {path}")
        return None
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        problems.append(f"{path} is not readable JSON ({type(e).__name__}); download it again")
        return None


def _split_name(split: str, split_scheme: str) -> str:
    """``split``, followed by its scheme when that is not ``official``."""
    return split if split_scheme == "official" else f"{split} ({split_scheme})"


def _nuscenes_maps(root: Path, logs: list, problems: list[str]) -> None:
    from safemap_geo.data.real.nuscenes_map import MAP_VERSION, map_version

    need = ".".join(map(str, MAP_VERSION))
    for location in sorted({str(r.get("location")) for r in logs if isinstance(r, dict)}):
        path = root / "maps" / "expansion" / f"{location}.json"
        if not path.is_file():
            problems.append(
                f"missing map expansion {path}: download the map expansion v{need}+ from nuscenes.org and "
                f"unzip it into {root / 'maps'}"
            )
            continue
        data = _json(path, problems)
        version = str(data.get("version", "unknown")) if isinstance(data, dict) else None
        if version is not None and map_version(version) < MAP_VERSION:
            problems.append(f"map expansion {path} has version {version}; v{need} or newer is required")


def check_nuscenes_root(
    root: str | Path,
    version: str,
    splits: Sequence[str] = (),
    split_scheme: str = "official",
    lidar_depth: bool = False,
) -> list[str]:
    """The problems of a nuScenes root for ``version`` and the scene lists ``splits`` of ``split_scheme``
    (empty: all fine).

    Checked: ``<root>/<version>/`` with every table the reader uses, ``samples/<camera>/`` for the six
    cameras, with ``lidar_depth`` ``samples/LIDAR_TOP/`` holding ``.pcd.bin`` sweeps,
    ``maps/expansion/<location>.json`` (v1.3+) for every location of the ``log`` table, and that the scenes
    of each split are in the ``scene`` table.
    """
    from safemap_geo.data.real.nuscenes import CAMERAS, TABLES, VERSIONS, scheme_splits

    root = Path(root).expanduser()
    if not root.is_dir():
        return [f"data.root {root} is not a directory"]
    if version not in VERSIONS:
        return [f"unknown version {version!r}; valid versions are {list(VERSIONS)}"]
    problems: list[str] = []
    tables = root / version
    if not tables.is_dir():
        present = sorted(p.name for p in root.glob("v1.0-*") if p.is_dir())
        return [f"no {tables}/ (the tables of {version}); this root holds {present or 'no v1.0-* folder'}"]
    for name in TABLES:
        if not (tables / f"{name}.json").is_file():
            problems.append(f"missing table {tables / f'{name}.json'}")
    for camera in CAMERAS:
        if not (root / "samples" / camera).is_dir():
            problems.append(f"missing image folder {root / 'samples' / camera}/ (the key-frame images)")
    if lidar_depth and not any((root / "samples" / "LIDAR_TOP").glob("*.pcd.bin")):
        problems.append(f"no LiDAR sweeps in {root / 'samples' / 'LIDAR_TOP'}/ ({_NO_LIDAR})")
    logs = _json(tables / "log.json", []) or []
    _nuscenes_maps(root, logs, problems)
    scenes = {r.get("name") for r in (_json(tables / "scene.json", []) or []) if isinstance(r, dict)}
    known = scheme_splits(split_scheme)
    for split in splits:
        if split not in known:
            problems.append(
                f"unknown split {split!r} for split_scheme {split_scheme!r}; valid splits are {sorted(known)}"
            )
            continue
        absent = [s for s in known[split] if s not in scenes]
        if scenes and absent:
            problems.append(
                f"split {_split_name(split, split_scheme)}: {len(absent)} of {len(known[split])} scenes are "
                f"not in {tables / 'scene.json'} (first: {absent[0]}); is {version} the version of this "
                "split?"
            )
    return problems


def _av2_log_problems(log: Path, lidar_depth: bool = False) -> list[str]:
    from safemap_geo.data.real.argoverse2 import CAMERAS
    from safemap_geo.data.real.feather import check_feather

    needed = [
        log / "calibration" / "intrinsics.feather",
        log / "calibration" / "egovehicle_SE3_sensor.feather",
        log / "city_SE3_egovehicle.feather",
    ]
    problems = [f"missing file {p}" for p in needed if not p.is_file()]
    if not any((log / "map").glob("log_map_archive_*.json")):
        problems.append(f"no {log / 'map'}/log_map_archive_*.json (the log's vector map)")
    sweeps = sorted((log / "sensors" / "lidar").glob("*.feather"))
    if not sweeps:
        problems.append(f"no sweeps in {log / 'sensors' / 'lidar'}/ (samples follow the lidar sweeps)")
    elif lidar_depth and check_feather(sweeps[0]) is not None:
        problems.append(f"lidar sweep {sweeps[0]} is no feather file ({_NO_LIDAR})")
    for camera in CAMERAS:
        if not any((log / "sensors" / "cameras" / camera).glob("*.jpg")):
            problems.append(f"no images in {log / 'sensors' / 'cameras' / camera}/")
    return problems


def _av2_split_logs(root: Path, split: str, split_scheme: str, problems: list[str]) -> list[Path]:
    """The log folders of a split (a line in ``problems`` for listed logs absent from the root)."""
    from safemap_geo.data.real.argoverse2 import SPLITS
    from safemap_geo.data.real.splits import find_logs, split_lists

    if split_scheme == "official":
        folder = root / split
        logs = sorted(p for p in folder.iterdir() if p.is_dir()) if folder.is_dir() else []
        if not logs:
            problems.append(f"no logs in {folder}/ (data.root must hold {split}/<log id>/)")
        return logs
    ids = split_lists("av2", split_scheme)[split]
    logs, missing = find_logs(root, ids, SPLITS)
    if missing:
        problems.append(
            f"split {_split_name(split, split_scheme)}: {len(missing)} of {len(ids)} listed logs are in "
            f"none of {root}/{{{','.join(SPLITS)}}}/ (first: {missing[0]})"
        )
    return logs


def check_av2_root(
    root: str | Path,
    splits: Sequence[str] = ("train", "val"),
    split_scheme: str = "official",
    lidar_depth: bool = False,
) -> list[str]:
    """The problems of an Argoverse 2 sensor root for ``splits`` of ``split_scheme`` (empty: all fine).

    Checked: the split's logs (``<root>/<split>/<log id>/``, or for ``disjoint`` each listed log id in any
    of ``train/``, ``val/``, ``test/``), each with the calibration, the poses, the map archive, lidar sweeps
    (with ``lidar_depth`` the first one a whole feather file) and every ring camera's images.
    """
    from safemap_geo.data.real.argoverse2 import check_split

    root = Path(root).expanduser()
    if not root.is_dir():
        return [f"data.root {root} is not a directory"]
    problems: list[str] = []
    for split in splits:
        try:
            check_split(split, split_scheme)
        except ValueError as e:
            problems.append(str(e))
            continue
        for log in _av2_split_logs(root, split, split_scheme, problems):
            problems += _av2_log_problems(log, lidar_depth)
    return problems
