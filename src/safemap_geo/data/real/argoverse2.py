"""Argoverse 2 sensor data set read from its own files (``pyarrow`` feather + ``json``, no ``av2`` package).

Layout (``root``; pyarrow is the ``[av2]`` extra)::

    <root>/<split>/<log id>/calibration/intrinsics.feather           fx/fy/cx/cy_px k1-3 width/height_px
    <root>/<split>/<log id>/calibration/egovehicle_SE3_sensor.feather  qw qx qy qz tx_m ty_m tz_m per sensor
    <root>/<split>/<log id>/city_SE3_egovehicle.feather               timestamp_ns + pose
    <root>/<split>/<log id>/map/log_map_archive_*.json                lane segments, crossings, drivable areas
    <root>/<split>/<log id>/sensors/cameras/ring_*/<timestamp_ns>.jpg
    <root>/<split>/<log id>/sensors/lidar/<timestamp_ns>.feather      the sample clock; x y z in the ego frame

Splits: ``split_scheme="official"`` reads the logs of the split's folder; ``"disjoint"`` the logs of
StreamMapNet's geographically disjoint ``train`` / ``val`` lists (``resources/av2_splits_disjoint.json``),
each found in whichever of ``train/``, ``val/``, ``test/`` holds it (a listed log absent from the root is
counted under ``log_not_in_root`` and logged once). Image paths name the log's own folder.

A sample is a lidar sweep: each of the seven ring cameras contributes its image nearest in time, which must
lie within 25 ms. A sweep before a camera's first image or after its last (the ends of a log, beyond 25 ms)
is dropped and counted under ``outside_camera_time``, as StreamMapNet's converter discards unsynchronised
sweeps; a sweep inside the cameras' time span without an image within 25 ms is a missing image (an error,
or dropped under ``no_image_within_25ms`` with ``skip_missing``). Each camera's ``ego_T_cam`` is composed
through the ego pose at its own image time into the sweep's ego frame (poses are the
``city_SE3_egovehicle`` rows nearest in time). Images keep their aspect: each is scaled to fit
``image_size`` and zero-padded bottom / right, its camera matrix scaled per axis
(:mod:`~safemap_geo.data.real.images`).

GT (:mod:`~safemap_geo.data.map_gt` with :data:`~safemap_geo.data.map_gt.AV2_RULES`, StreamMapNet's
``AV2MapExtractor``): the map (points with z) is moved into the sweep's ego frame with the full 3-D pose;
dividers = lane-segment boundaries painted as markings (mark type other than NONE / UNKNOWN, right then left
boundary of each segment in map order), cleaned (:mod:`~safemap_geo.data.map_cleanup`); crossings = the
polygon between each crossing's two edges; boundaries = the outline of the union of drivable areas. Each
instance has an id stable through the log (:mod:`~safemap_geo.data.real.instance_ids`: lane-segment and
crossing ids, linked frame to frame).

Each record names its sweep's file (``lidar``; the points are in the sweep's ego frame, so ``ego_T_lidar``
is the identity); with ``lidar_depth`` every sample's sweep must be a whole feather file, read for the depth
targets (:mod:`~safemap_geo.data.real.lidar`).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from safemap_geo.data.map_gt import AV2_RULES, WINDOW, map_instances
from safemap_geo.data.real import base
from safemap_geo.data.real.av2_map import load_av2_map
from safemap_geo.data.real.feather import read_feather
from safemap_geo.data.real.images import check_jpeg
from safemap_geo.data.real.instance_ids import source_keys, with_ids
from safemap_geo.data.real.lidar import check_lidar_file
from safemap_geo.data.real.splits import check_split_scheme, find_logs, split_lists

__all__ = [
    "CAMERAS",
    "MATCH_TOLERANCE_NS",
    "Argoverse2",
    "Argoverse2DataModule",
    "build_av2_index",
    "load_av2_map",
    "read_feather",
]

CAMERAS: tuple[str, ...] = (
    "ring_front_center",
    "ring_front_left",
    "ring_front_right",
    "ring_side_left",
    "ring_side_right",
    "ring_rear_left",
    "ring_rear_right",
)
MATCH_TOLERANCE_NS = 25_000_000
SPLITS = ("train", "val", "test")
POSE_COLUMNS = ("qw", "qx", "qy", "qz", "tx_m", "ty_m", "tz_m")


def _columns(path: Path, names: Sequence[str]) -> dict[str, np.ndarray]:
    cols = read_feather(path)
    missing = [n for n in names if n not in cols]
    if missing:
        raise ValueError(f"Argoverse 2: {path} lacks the columns {missing}")
    return cols


def _poses(cols: dict[str, np.ndarray], i: int) -> np.ndarray:
    return base.pose_matrix([cols[k][i] for k in POSE_COLUMNS[:4]], [cols[k][i] for k in POSE_COLUMNS[4:]])


def check_split(split: str, split_scheme: str = "official") -> str:
    """``split`` if it is a split of ``split_scheme``: a folder of the root (``train``, ``val``, ``test``)
    for ``official``, a list (``train``, ``val``) for ``disjoint``; else ValueError."""
    valid = list(
        SPLITS if check_split_scheme(split_scheme) == "official" else split_lists("av2", split_scheme)
    )
    if split not in valid:
        raise ValueError(
            f"Argoverse 2: unknown split {split!r} for split_scheme {split_scheme!r}; "
            f"valid splits are {valid}"
        )
    return split


def _log_dirs(root: Path, split: str, split_scheme: str = "official") -> tuple[list[Path], list[str]]:
    """``(the split's log folders sorted by log id, the listed log ids absent from the root)``."""
    check_split(split, split_scheme)
    if split_scheme != "official":
        ids = split_lists("av2", split_scheme)[split]
        found, missing = find_logs(root, ids, SPLITS)
        if not found:
            raise ValueError(
                f"Argoverse 2: {root} holds none of the {len(ids)} logs of split {split!r} ({split_scheme} "
                f"scheme) in its {'/, '.join(SPLITS)}/ folders"
            )
        return sorted(found, key=lambda p: p.name), missing
    d = root / split
    if not d.is_dir():
        raise ValueError(f"Argoverse 2: {d} is not a directory (data.root must hold {split}/<log id>/)")
    return sorted(p for p in d.iterdir() if p.is_dir()), []


def _stamps(folder: Path, suffix: str) -> np.ndarray:
    if not folder.is_dir():
        return np.zeros(0, dtype=np.int64)
    return np.array(
        sorted(int(p.stem) for p in folder.glob(f"*{suffix}") if p.stem.isdigit()), dtype=np.int64
    )


def _nearest(sorted_stamps: np.ndarray, t: int) -> int:
    """Index of the stamp nearest to ``t`` (``sorted_stamps`` non-empty, ascending)."""
    i = int(np.searchsorted(sorted_stamps, t))
    if i == 0:
        return 0
    if i == len(sorted_stamps):
        return i - 1
    return i if sorted_stamps[i] - t < t - sorted_stamps[i - 1] else i - 1


class _LogPoses:
    """A log's ``city_SE3_egovehicle`` rows, looked up by the nearest time."""

    def __init__(self, log_dir: Path) -> None:
        path = log_dir / "city_SE3_egovehicle.feather"
        self.cols = _columns(path, ("timestamp_ns", *POSE_COLUMNS))
        self.order = np.argsort(self.cols["timestamp_ns"])
        self.times = self.cols["timestamp_ns"][self.order].astype(np.int64)
        if len(self.times) == 0:
            raise ValueError(f"Argoverse 2: {path} has no poses")

    def at(self, t: int) -> np.ndarray:
        """The (4, 4) ``city_T_ego`` nearest in time to ``t`` (ns)."""
        return _poses(self.cols, int(self.order[_nearest(self.times, t)]))


def _calibration(log_dir: Path, cameras: Sequence[str]) -> dict[str, tuple[np.ndarray, int, int, np.ndarray]]:
    """Per camera: ``(K (3, 3), width, height, ego_T_cam (4, 4))`` from the log's calibration feathers."""
    cal = log_dir / "calibration"
    intr = _columns(
        cal / "intrinsics.feather",
        ("sensor_name", "fx_px", "fy_px", "cx_px", "cy_px", "width_px", "height_px"),
    )
    ext = _columns(cal / "egovehicle_SE3_sensor.feather", ("sensor_name", *POSE_COLUMNS))
    i_names, e_names = [str(n) for n in intr["sensor_name"]], [str(n) for n in ext["sensor_name"]]
    unknown = [c for c in cameras if c not in i_names or c not in e_names]
    if unknown:
        raise ValueError(
            f"Argoverse 2: unknown camera {unknown[0]!r}; {cal} calibrates "
            f"{sorted(set(i_names) & set(e_names))}"
        )
    out = {}
    for c in cameras:
        i, j = i_names.index(c), e_names.index(c)
        K = np.eye(3)
        K[0, 0], K[0, 2], K[1, 1], K[1, 2] = (intr[k][i] for k in ("fx_px", "cx_px", "fy_px", "cy_px"))
        out[c] = (K, int(intr["width_px"][i]), int(intr["height_px"][i]), _poses(ext, j))
    return out


def _sensor_stamps(log_dir: Path, cameras: Sequence[str]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """``(sweep times, {camera: image times})`` of a log (ns, ascending); BadSample when a folder is empty."""
    sensors = log_dir / "sensors"
    if not sensors.is_dir():
        raise base.BadSample("no_sensors", f"Argoverse 2: log {log_dir} has no sensors/ folder")
    sweeps = _stamps(sensors / "lidar", ".feather")
    if len(sweeps) == 0:
        raise base.BadSample(
            "no_lidar_sweeps", f"Argoverse 2: log {log_dir}: no sweeps in {sensors / 'lidar'}"
        )
    images = {}
    for c in cameras:
        images[c] = _stamps(sensors / "cameras" / c, ".jpg")
        if len(images[c]) == 0:
            raise base.BadSample(
                "no_camera_images", f"Argoverse 2: log {log_dir}: no images in {sensors / 'cameras' / c}"
            )
    return sweeps, images


def _sweep_cameras(
    root: Path, rel_log: str, t: int, calib: dict, images: dict, poses: _LogPoses
) -> list[dict]:
    """The camera records of the sweep at ``t``: image file, size, K and ``ego_T_cam`` in the sweep's ego
    frame (through the ego pose at the image's time). Raises BadSample (module docstring)."""
    key_T_city = np.linalg.inv(poses.at(t))
    out = []
    for c, (K, w, h, ego_T_cam) in calib.items():
        stamps = images[c]
        ts = int(stamps[_nearest(stamps, t)])
        if abs(ts - t) > MATCH_TOLERANCE_NS:
            outside = t < stamps[0] - MATCH_TOLERANCE_NS or t > stamps[-1] + MATCH_TOLERANCE_NS
            if outside:
                raise base.BadSample(
                    "outside_camera_time",
                    f"Argoverse 2: {rel_log} sweep {t}: outside the {c} images' time span",
                )
            raise base.BadSample(
                "no_image_within_25ms", f"Argoverse 2: {rel_log} sweep {t}: no {c} image within 25 ms"
            )
        rel = f"{rel_log}/sensors/cameras/{c}/{ts}.jpg"
        problem = check_jpeg(root / rel)
        if problem is not None:
            raise base.BadSample(
                f"{problem}_image", f"Argoverse 2: {rel_log} sweep {t}: image {root / rel} is {problem}"
            )
        ego = key_T_city @ poses.at(ts) @ ego_T_cam
        out.append({"file": rel, "width": w, "height": h, "K": K.tolist(), "ego_T_cam": ego.tolist()})
    return out


def _sweep_lidar(root: Path, rel_log: str, t: int, required: bool) -> dict:
    """The record's ``lidar`` entry of the sweep at ``t``; BadSample when ``required`` and its file is
    missing or no feather file."""
    rel = f"{rel_log}/sensors/lidar/{t}.feather"
    problem = check_lidar_file(root / rel, "av2") if required else None
    if problem is not None:
        what = f"LiDAR file {root / rel} is {problem}"
        raise base.BadSample(f"{problem}_lidar", f"Argoverse 2: {rel_log} sweep {t}: {what}")
    return {"file": rel, "ego_T_lidar": np.eye(4).tolist()}


def _log_samples(
    root: Path, log_dir: Path, cameras: Sequence[str], window, drops: base.Drops, lidar_depth: bool = False
) -> list:
    """The sample records of one log (its bad sweeps, or the whole log, counted in ``drops``)."""
    calib = _calibration(log_dir, cameras)
    poses = _LogPoses(log_dir)
    geometry = load_av2_map(log_dir)
    try:
        sweeps, images = _sensor_stamps(log_dir, cameras)
    except base.BadSample as e:
        drops.add(e)
        return []
    samples = []
    rel_log = f"{log_dir.parent.name}/{log_dir.name}"
    for t in sweeps.tolist():
        try:
            cams = _sweep_cameras(root, rel_log, t, calib, images, poses)
            lidar = _sweep_lidar(root, rel_log, t, lidar_depth)
        except base.BadSample as e:
            drops.add(e, always=e.reason == "outside_camera_time")  # a log's ends: discarded as StreamMapNet
            continue
        city_T_ego = poses.at(t)
        gt_pts, gt_labels = map_instances(geometry, city_T_ego, window, rules=AV2_RULES)
        samples.append(
            {
                "token": f"{log_dir.name}/{t}",
                "scene": log_dir.name,
                "timestamp": t,
                "cameras": cams,
                "lidar": lidar,
                "city_T_ego": city_T_ego.tolist(),
                "gt_pts": [p.tolist() for p in gt_pts],
                "gt_labels": gt_labels.tolist(),
                "gt_keys": source_keys(geometry, city_T_ego, gt_pts, gt_labels, window, AV2_RULES),
            }
        )
    return with_ids(samples)


def build_av2_index(
    root: str | os.PathLike,
    split: str,
    cameras: Sequence[str] = CAMERAS,
    window=WINDOW,
    skip_missing: bool = False,
    split_scheme: str = "official",
    lidar_depth: bool = False,
) -> dict:
    """Scan the logs of a split (of ``split_scheme``): one record per lidar sweep with every camera within
    25 ms (module docstring); with ``lidar_depth`` each sweep's file must be a whole feather file.

    Raises:
        ValueError: an unknown split or camera; a missing or unreadable feather or map; a log without
            sensors, sweeps or images of a camera, a missing image within 25 ms, a corrupt image or (with
            ``lidar_depth``) sweep file (each named; with ``skip_missing`` these drop the log or sweep and
            are counted); no samples at all.
    """
    root = Path(root)
    logs, missing = _log_dirs(root, split, split_scheme)
    if not logs:
        raise ValueError(f"Argoverse 2: {root / split} holds no log folders")
    drops = base.Drops(skip_missing)
    for log_id in missing:
        where = f"{root}/{{{','.join(SPLITS)}}}/{log_id}"
        drops.add(
            base.BadSample("log_not_in_root", f"Argoverse 2: listed log {where} is absent"), always=True
        )
    samples: list[dict] = []
    for log_dir in base.progress(logs, f"Argoverse 2 {split}"):
        samples += _log_samples(root, log_dir, cameras, window, drops, lidar_depth)
    base.require_samples(samples, drops, f"Argoverse 2 {split} ({root / split}, {split_scheme} scheme)")
    return {"format": "av2", "split": split, "cameras": list(cameras), "samples": samples, **drops.record()}


def _sources(root: Path, split: str, split_scheme: str) -> list[Path]:
    out = []
    for d in _log_dirs(root, split, split_scheme)[0]:
        out += [
            d / "city_SE3_egovehicle.feather",
            d / "calibration" / "intrinsics.feather",
            d / "calibration" / "egovehicle_SE3_sensor.feather",
            *sorted((d / "map").glob("*.json")),
        ]
    return [p for p in out if p.is_file()]


class Argoverse2(base.RealDataset):
    """The lidar-sweep samples of one split of an Argoverse 2 sensor root (module docstring).

    Args:
        root: the root holding ``train/``, ``val/``, ``test/`` log folders.
        split: ``train``, ``val`` or ``test`` (``train`` or ``val`` for ``split_scheme="disjoint"``).
        image_size: (H, W); every image is scaled to fit and padded.
        cameras, cache_dir, skip_missing, size, window, split_scheme, sequence, lidar_depth: as
            :class:`~safemap_geo.data.real.nuscenes.NuScenes` (``depth`` from the sweep's points).
    """

    check_split = staticmethod(check_split)

    def __init__(
        self,
        root: str | os.PathLike,
        split: str,
        image_size: Sequence[int] = (192, 256),
        cameras: Sequence[str] = CAMERAS,
        *,
        window=WINDOW,
        cache_dir: str | os.PathLike | None = None,
        skip_missing: bool = False,
        size: int | None = None,
        split_scheme: str = "official",
        sequence: Mapping[str, Any] | None = None,
        lidar_depth: bool = False,
    ) -> None:
        check_split(split, split_scheme)
        root = Path(root).expanduser()
        cameras, lidar = tuple(str(c) for c in cameras), bool(lidar_depth)
        args = (root, split, cameras, window, skip_missing, split_scheme, lidar)
        extra = {"lidar_depth": lidar}
        index = base.load_or_build_index(
            cache_dir,
            base.index_key("av2", root, split, cameras, window, skip_missing, split_scheme, **extra),
            _sources(root, split, split_scheme),
            lambda: build_av2_index(*args),
        )
        kw = {"skip_missing": skip_missing, "size": size, "sequence": sequence, "lidar_depth": lidar}
        super().__init__(root, index, image_size, pad=True, **kw)


class Argoverse2DataModule(base.RealDataModule):
    """Argoverse 2 splits as train / val / test loaders (``conf/data/av2.yaml``); options as
    :class:`~safemap_geo.data.real.base.RealDataModule`, the splits being the sensor root's folders
    (``split_scheme="official"``) or StreamMapNet's disjoint log lists (``"disjoint"``)."""

    dataset_class = Argoverse2
    layout = "the Argoverse 2 sensor root (holding train/, val/, test/)"
