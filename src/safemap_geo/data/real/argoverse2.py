"""Argoverse 2 sensor data set read from its own files (``pyarrow`` feather + ``json``, no ``av2`` package).

Layout (``root``; pyarrow is the ``[av2]`` extra)::

    <root>/<split>/<log id>/calibration/intrinsics.feather           fx/fy/cx/cy_px k1-3 width/height_px
    <root>/<split>/<log id>/calibration/egovehicle_SE3_sensor.feather  qw qx qy qz tx_m ty_m tz_m per sensor
    <root>/<split>/<log id>/city_SE3_egovehicle.feather               timestamp_ns + pose
    <root>/<split>/<log id>/map/log_map_archive_*.json                lane segments, crossings, drivable areas
    <root>/<split>/<log id>/sensors/cameras/ring_*/<timestamp_ns>.jpg
    <root>/<split>/<log id>/sensors/lidar/<timestamp_ns>.feather      (names only: the sample clock)

A sample is a lidar sweep: each of the seven ring cameras contributes its image nearest in time, which must
lie within 25 ms (else the sample is dropped and counted under ``no_image_within_25ms``). Each camera's
``ego_T_cam`` is composed through the ego pose at its own image time into the sweep's ego frame (poses are
the ``city_SE3_egovehicle`` rows nearest in time). Images keep their aspect: each is scaled to fit
``image_size`` and zero-padded bottom / right, so the portrait front camera (1550 x 2048) is padded and its
camera matrix only takes the one scale. GT (:mod:`~safemap_geo.data.map_gt`): dividers = lane-segment
boundaries painted as markings (mark type other than NONE / UNKNOWN), each shared boundary once; crossings =
the polygon between each crossing's two edges; boundaries = the outline of the union of drivable areas.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path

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
NOT_PAINTED = ("NONE", "UNKNOWN")
SPLITS = ("train", "val", "test")


def read_feather(path: Path) -> dict[str, np.ndarray]:
    """The columns of a feather file as numpy arrays (pyarrow, the ``[av2]`` extra)."""
    try:
        import pyarrow.feather as feather
    except ImportError:  # pragma: no cover - the extra is installed by `make install`
        raise ValueError("Argoverse 2 needs pyarrow: pip install 'safemap-geo[av2]'") from None
    if not path.is_file():
        raise ValueError(f"Argoverse 2: missing file {path}")
    try:
        table = feather.read_table(str(path))
    except Exception as e:  # noqa: BLE001 - any arrow error is a bad file
        raise ValueError(f"Argoverse 2: {path} is not a readable feather file ({type(e).__name__})") from None
    return {name: table.column(name).to_numpy() for name in table.column_names}


def _columns(path: Path, names: Sequence[str]) -> dict[str, np.ndarray]:
    cols = read_feather(path)
    missing = [n for n in names if n not in cols]
    if missing:
        raise ValueError(f"Argoverse 2: {path} lacks the columns {missing}")
    return cols


def _poses(cols: dict[str, np.ndarray], i: int) -> np.ndarray:
    return pose_matrix(
        [cols[k][i] for k in ("qw", "qx", "qy", "qz")], [cols[k][i] for k in ("tx_m", "ty_m", "tz_m")]
    )


def _xy(points: list[dict], what: str, path: Path) -> list[tuple[float, float]]:
    try:
        return [(float(p["x"]), float(p["y"])) for p in points]
    except (KeyError, TypeError, ValueError):
        raise ValueError(f"Argoverse 2 map {path}: {what} has points without x / y") from None


def load_av2_map(log_dir: Path) -> MapGeometry:
    """The log's map (``map/log_map_archive_*.json``) as :class:`MapGeometry` in the city frame."""
    found = sorted((log_dir / "map").glob("log_map_archive_*.json"))
    if not found:
        raise ValueError(f"Argoverse 2: no map/log_map_archive_*.json in {log_dir}")
    path = found[0]
    try:
        data = json.loads(path.read_text())
    except ValueError as e:
        raise ValueError(f"Argoverse 2 map {path} is not valid JSON ({e})") from None
    dividers, seen = [], set()
    for seg in data.get("lane_segments", {}).values():
        for side in ("left", "right"):
            if str(seg.get(f"{side}_lane_mark_type", "NONE")).upper() in NOT_PAINTED:
                continue
            pts = _xy(seg.get(f"{side}_lane_boundary", []), f"lane segment {seg.get('id')}", path)
            if len(pts) < 2:
                continue
            key = tuple(np.round(np.asarray(pts), 2).ravel())
            rkey = tuple(np.round(np.asarray(pts[::-1]), 2).ravel())
            if key in seen or rkey in seen:  # a boundary shared by two lanes, stored once per lane
                continue
            seen.add(key)
            dividers.append(LineString(pts))
    crossings = []
    for pc in data.get("pedestrian_crossings", {}).values():
        e1 = _xy(pc.get("edge1", []), f"pedestrian crossing {pc.get('id')}", path)
        e2 = _xy(pc.get("edge2", []), f"pedestrian crossing {pc.get('id')}", path)
        if len(e1) >= 2 and len(e2) >= 2:
            poly = Polygon(e1 + e2[::-1])
            crossings.append(poly if poly.is_valid else poly.buffer(0))
    drivable = []
    for da in data.get("drivable_areas", {}).values():
        pts = _xy(da.get("area_boundary", []), f"drivable area {da.get('id')}", path)
        if len(pts) >= 3:
            poly = Polygon(pts)
            drivable.append(poly if poly.is_valid else poly.buffer(0))
    return MapGeometry(dividers, [c for c in crossings if c.area > 0], [d for d in drivable if d.area > 0])


def check_split(split: str) -> str:
    """``split`` if it is a split folder of the root (``train``, ``val``, ``test``); else ValueError."""
    if split not in SPLITS:
        raise ValueError(f"Argoverse 2: unknown split {split!r}; valid splits are {list(SPLITS)}")
    return split


def _log_dirs(root: Path, split: str) -> list[Path]:
    d = root / check_split(split)
    if not d.is_dir():
        raise ValueError(f"Argoverse 2: {d} is not a directory (data.root must hold {split}/<log id>/)")
    return sorted(p for p in d.iterdir() if p.is_dir())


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


def build_av2_index(
    root: str | os.PathLike,
    split: str,
    cameras: Sequence[str] = CAMERAS,
    window=WINDOW,
    skip_missing: bool = False,
) -> dict:
    """Scan the logs of a split: one record per lidar sweep with every camera within 25 ms."""
    root = Path(root)
    dropped: dict[str, int] = {}
    samples: list[dict] = []

    def drop(reason: str, message: str) -> None:
        if not skip_missing:
            raise ValueError(message)
        dropped[reason] = dropped.get(reason, 0) + 1

    for log_dir in progress(_log_dirs(root, split), f"Argoverse 2 {split}"):
        cal = log_dir / "calibration"
        intr = _columns(
            cal / "intrinsics.feather",
            ("sensor_name", "fx_px", "fy_px", "cx_px", "cy_px", "width_px", "height_px"),
        )
        ext = _columns(
            cal / "egovehicle_SE3_sensor.feather",
            ("sensor_name", "qw", "qx", "qy", "qz", "tx_m", "ty_m", "tz_m"),
        )
        city = _columns(
            log_dir / "city_SE3_egovehicle.feather",
            ("timestamp_ns", "qw", "qx", "qy", "qz", "tx_m", "ty_m", "tz_m"),
        )
        i_names, e_names = [str(n) for n in intr["sensor_name"]], [str(n) for n in ext["sensor_name"]]
        unknown = [c for c in cameras if c not in i_names or c not in e_names]
        if unknown:
            raise ValueError(
                f"Argoverse 2: unknown camera {unknown[0]!r}; {cal} calibrates "
                f"{sorted(set(i_names) & set(e_names))}"
            )
        order = np.argsort(city["timestamp_ns"])
        pose_t = city["timestamp_ns"][order].astype(np.int64)
        if len(pose_t) == 0:
            raise ValueError(f"Argoverse 2: {log_dir / 'city_SE3_egovehicle.feather'} has no poses")
        geometry = load_av2_map(log_dir)
        cams = {}
        for c in cameras:
            i, j = i_names.index(c), e_names.index(c)
            K = np.array(
                [
                    [intr["fx_px"][i], 0.0, intr["cx_px"][i]],
                    [0.0, intr["fy_px"][i], intr["cy_px"][i]],
                    [0.0, 0.0, 1.0],
                ],
                dtype=np.float64,
            )
            cams[c] = (
                K,
                int(intr["width_px"][i]),
                int(intr["height_px"][i]),
                _poses(ext, j),
                _stamps(log_dir / "sensors" / "cameras" / c, ".jpg"),
            )
        for t in _stamps(log_dir / "sensors" / "lidar", ".feather").tolist():
            city_T_key = _poses(city, int(order[_nearest(pose_t, t)]))
            key_T_city = np.linalg.inv(city_T_key)
            rec_cams, bad = [], None
            for c in cameras:
                K, w, h, ego_T_cam, stamps = cams[c]
                k = _nearest(stamps, t) if len(stamps) else -1
                if k < 0 or abs(int(stamps[k]) - t) > MATCH_TOLERANCE_NS:
                    bad = (
                        "no_image_within_25ms",
                        f"Argoverse 2: log {log_dir.name} sweep {t}: no {c} image within 25 ms",
                    )
                    break
                ts = int(stamps[k])
                rel = f"{split}/{log_dir.name}/sensors/cameras/{c}/{ts}.jpg"
                problem = check_jpeg(root / rel)
                if problem is not None:
                    bad = (
                        f"{problem}_image",
                        f"Argoverse 2: log {log_dir.name} sweep {t}: image {root / rel} is {problem}",
                    )
                    break
                city_T_cam_ego = _poses(city, int(order[_nearest(pose_t, ts)]))
                rec_cams.append(
                    {
                        "file": rel,
                        "width": w,
                        "height": h,
                        "K": K.tolist(),
                        "ego_T_cam": (key_T_city @ city_T_cam_ego @ ego_T_cam).tolist(),
                    }
                )
            if bad is not None:
                if bad[0] == "no_image_within_25ms":  # a sweep without a full set of images: always dropped
                    dropped[bad[0]] = dropped.get(bad[0], 0) + 1
                else:
                    drop(*bad)
                continue
            gt_pts, gt_labels = map_instances(geometry, city_T_key, window)
            samples.append(
                {
                    "token": f"{log_dir.name}/{t}",
                    "scene": log_dir.name,
                    "timestamp": t,
                    "cameras": rec_cams,
                    "gt_pts": [p.tolist() for p in gt_pts],
                    "gt_labels": gt_labels.tolist(),
                }
            )
    return {"format": "av2", "split": split, "cameras": list(cameras), "samples": samples, "dropped": dropped}


def _sources(root: Path, split: str) -> list[Path]:
    out = []
    for d in _log_dirs(root, split):
        out += [
            d / "city_SE3_egovehicle.feather",
            d / "calibration" / "intrinsics.feather",
            d / "calibration" / "egovehicle_SE3_sensor.feather",
            *sorted((d / "map").glob("*.json")),
        ]
    return [p for p in out if p.is_file()]


class Argoverse2(RealDataset):
    """The lidar-sweep samples of one split of an Argoverse 2 sensor root (module docstring).

    Args:
        root: the root holding ``train/``, ``val/``, ``test/`` log folders.
        split: ``train``, ``val`` or ``test``.
        image_size: (H, W); every image is scaled to fit and padded.
        cameras, cache_dir, skip_missing, size, window: as :class:`~safemap_geo.data.real.nuscenes.NuScenes`.
    """

    check_split = staticmethod(check_split)

    def __init__(
        self,
        root: str | os.PathLike,
        split: str,
        image_size: Sequence[int] = (192, 256),
        cameras: Sequence[str] = CAMERAS,
        cache_dir: str | os.PathLike | None = None,
        skip_missing: bool = False,
        size: int | None = None,
        window=WINDOW,
    ) -> None:
        check_split(split)
        root = Path(root).expanduser()
        cameras = tuple(str(c) for c in cameras)
        key = {
            "format": "av2",
            "root": str(root.resolve()),
            "split": split,
            "cameras": list(cameras),
            "window": [list(w) for w in window],
            "skip_missing": bool(skip_missing),
        }
        index = load_or_build_index(
            cache_dir,
            key,
            _sources(root, split),
            lambda: build_av2_index(root, split, cameras, window, skip_missing),
        )
        super().__init__(root, index, image_size, pad=True, skip_missing=skip_missing, size=size)


class Argoverse2DataModule(RealDataModule):
    """Argoverse 2 splits as train / val / test loaders (``conf/data/av2.yaml``); options as
    :class:`~safemap_geo.data.real.base.RealDataModule`, the splits being the sensor root's folders."""

    dataset_class = Argoverse2
    layout = "the Argoverse 2 sensor root (holding train/, val/, test/)"
