"""SynthRoad written in a real data set's on-disk format (what ``safemap-export`` runs).

:func:`export_nuscenes` writes a nuScenes v1.0 root: the 13 tables of the version folder, one map expansion
(v1.3, location ``synthroad``) built from the scenes' road geometry, and the six key-frame JPEGs per sample.
Each SynthRoad sample becomes a key frame placed at its own pose in the map (scenes 400 m apart, seeded
yaw), in scenes named after the official split lists (``mini_train`` / ``mini_val`` for ``v1.0-mini``,
``train`` / ``val`` for ``v1.0-trainval``), so the official splits select them; with
``split_scheme="disjoint"`` they are named after the disjoint ``train`` / ``val`` lists instead, so that
scheme selects them. As in nuScenes, every camera
has its own ``sample_data`` ego pose (the vehicle moves a little between the key frame and each camera's
exposure), and its ``calibrated_sensor`` is the camera relative to that pose; composing them
(:mod:`~safemap_geo.data.real.nuscenes`) gives back SynthRoad's rig.

Map layers: ``double`` dividers are ``road_divider`` lines, the others ``lane_divider`` lines; crossings are
``ped_crossing`` polygons; the road area's polygons (holes kept) are ``road_segment`` polygons (and one
``drivable_area``). The images are SynthRoad's renders at the data set's image size; each key frame has a
LIDAR_TOP sweep cast against the scene (:mod:`~safemap_geo.data.real.export_lidar`) at the key frame's pose. A
:class:`~safemap_geo.data.synthroad.sequence.SynthRoadSequence` sample is written as consecutive key frames
of its scene, its previous frames first (:mod:`~safemap_geo.data.real.export_frames`).
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Mapping
from pathlib import Path

import cv2
import numpy as np
from shapely.geometry import LineString, MultiPolygon, Polygon

from safemap_geo.data.map_gt import MapGeometry, pose_matrix_2d
from safemap_geo.data.real.base import matrix_quaternion
from safemap_geo.data.real.export_frames import frames_per_sample, sample_frames
from safemap_geo.data.real.export_lidar import NUSCENES_EGO_T_LIDAR, nuscenes_sweep_bytes
from safemap_geo.data.real.nuscenes import scheme_splits
from safemap_geo.data.synthroad.dataset import SynthRoad
from safemap_geo.utils.io import atomic_write_bytes, atomic_write_json

__all__ = [
    "export_nuscenes",
    "road_polygons",
    "scene_map_geometry",
    "LOCATION",
    "CAMERA_DELAY_US",
    "CAMERA_DRIFT_M",
]

LOCATION = "synthroad"
CAMERA_DELAY_US = 8_000  # camera c is exposed c * 8 ms after the key frame
CAMERA_DRIFT_M = 0.08  # ... when the vehicle has moved c * 8 cm forward and turned c * 0.1 degree
_CAMERA_TURN_DEG = 0.1
_T0_US = 1_533_000_000_000_000
_SCENE_SPACING_M = 400.0
_SPLIT_LISTS = {
    "v1.0-mini": {"train": "mini_train", "val": "mini_val"},
    "v1.0-trainval": {"train": "train", "val": "val"},
}
_WRITTEN_TABLES = ("scene", "sample", "sample_data", "calibrated_sensor", "ego_pose", "sensor", "log", "map")
_EMPTY_TABLES = ("category", "attribute", "visibility", "instance", "sample_annotation")
_MAP_LAYERS = """node line polygon lane_divider road_divider ped_crossing road_segment lane drivable_area
walkway stop_line carpark_area road_block lane_connector traffic_light"""
LIDAR = "LIDAR_TOP"


def road_polygons(scene) -> list[Polygon]:
    """The polygons of a SynthRoad scene's road area (ego frame)."""
    area = scene.road_area
    return [area] if isinstance(area, Polygon) else list(area.geoms) if isinstance(area, MultiPolygon) else []


def scene_map_geometry(scene) -> MapGeometry:
    """A SynthRoad scene's map layers in its own ego frame (what both exporters write, moved to the map
    frame)."""
    return MapGeometry(
        [LineString(d.pts) for d in scene.dividers],
        [Polygon(c) for c in scene.crossings],
        road_polygons(scene),
    )


class _Tokens:
    """Deterministic 32-hex tokens (the nuScenes token shape)."""

    def __init__(self, salt: str) -> None:
        self.salt, self.count = salt, 0

    def __call__(self) -> str:
        self.count += 1
        return hashlib.md5(f"{self.salt}:{self.count}".encode()).hexdigest()


def _pose_record(token: str, T: np.ndarray, timestamp: int) -> dict:
    return {
        "token": token,
        "timestamp": int(timestamp),
        "rotation": matrix_quaternion(T),
        "translation": T[:3, 3].tolist(),
    }


class _MapWriter:
    """Accumulates map-expansion nodes, lines, polygons and layers in the map frame."""

    def __init__(self, token: _Tokens) -> None:
        self.token = token
        self.layers: dict[str, list] = {k: [] for k in _MAP_LAYERS.split()}

    def _nodes(self, pts: np.ndarray) -> list[str]:
        tokens = []
        for x, y in np.asarray(pts, dtype=np.float64):
            t = self.token()
            self.layers["node"].append({"token": t, "x": float(x), "y": float(y)})
            tokens.append(t)
        return tokens

    def line(self, pts: np.ndarray) -> str:
        t = self.token()
        self.layers["line"].append({"token": t, "node_tokens": self._nodes(pts)})
        return t

    def polygon(self, poly: Polygon) -> str:
        t = self.token()
        ext = np.asarray(poly.exterior.coords)[:-1]
        holes = [
            {"token": self.token(), "node_tokens": self._nodes(np.asarray(r.coords)[:-1])}
            for r in poly.interiors
        ]
        self.layers["polygon"].append({"token": t, "exterior_node_tokens": self._nodes(ext), "holes": holes})
        return t

    def add_scene(self, scene, city_T_ego: np.ndarray) -> None:
        R, t = city_T_ego[:2, :2], city_T_ego[:2, 3]

        def to_map(pts: np.ndarray) -> np.ndarray:
            return np.asarray(pts, dtype=np.float64) @ R.T + t

        for d in scene.dividers:
            layer = "road_divider" if d.style == "double" else "lane_divider"
            rec = {"token": self.token(), "line_token": self.line(to_map(d.pts))}
            rec.update(
                {"road_segment_token": ""} if layer == "road_divider" else {"lane_divider_segments": []}
            )
            self.layers[layer].append(rec)
        for c in scene.crossings:
            self.layers["ped_crossing"].append(
                {
                    "token": self.token(),
                    "polygon_token": self.polygon(Polygon(to_map(c))),
                    "road_segment_token": "",
                }
            )
        drivable = {"token": self.token(), "polygon_tokens": []}
        for p in road_polygons(scene):
            moved = Polygon(
                to_map(np.asarray(p.exterior.coords)), [to_map(np.asarray(r.coords)) for r in p.interiors]
            )
            ptok = self.polygon(moved)
            drivable["polygon_tokens"].append(ptok)
            self.layers["road_segment"].append(
                {
                    "token": self.token(),
                    "polygon_token": ptok,
                    "is_intersection": False,
                    "drivable_area_token": drivable["token"],
                }
            )
        self.layers["drivable_area"].append(drivable)


def _scene_names(split_scheme: str, version: str, split: str) -> tuple[str, ...]:
    """The scene names a split is exported under: the version's official list, or the disjoint one."""
    if split_scheme == "official":
        return scheme_splits(split_scheme)[_SPLIT_LISTS[version][split]]
    return scheme_splits(split_scheme)[split]


def _check_request(
    version: str, jpeg_quality: int, datasets: Mapping[str, SynthRoad], vdir: Path, overwrite: bool
):
    if version not in _SPLIT_LISTS:
        raise ValueError(f"export: version must be one of {sorted(_SPLIT_LISTS)}, got {version!r}")
    if not 1 <= int(jpeg_quality) <= 100:
        raise ValueError(f"export: jpeg_quality must be in [1, 100], got {jpeg_quality}")
    unknown = set(datasets) - set(_SPLIT_LISTS[version])
    if unknown:
        raise ValueError(
            f"export: splits {sorted(unknown)} cannot be exported; use {sorted(_SPLIT_LISTS[version])}"
        )
    if vdir.exists() and any(vdir.iterdir()) and not overwrite:
        raise ValueError(f"export: {vdir} exists and is not empty (pass overwrite=true to replace it)")


def _rig_rows(rig, tables: dict[str, list], token: _Tokens) -> dict[str, tuple[str, np.ndarray]]:
    """The ``sensor`` and ``calibrated_sensor`` rows of the rig; per camera ``(calibration token, drift)``:
    the camera is stored relative to its own exposure-time ego pose ``E_c = E_key @ drift_c``."""
    calibs = {}
    for c, name in enumerate(rig.names):
        sensor = token()
        tables["sensor"].append({"token": sensor, "channel": name, "modality": "camera"})
        drift = pose_matrix_2d(c * CAMERA_DRIFT_M, 0.0, math.radians(c * _CAMERA_TURN_DEG))
        C = np.linalg.inv(drift) @ rig.ego_T_cam[c].double().numpy()
        calibs[name] = (token(), drift)
        K = rig.intrinsics[c].double().numpy().tolist()
        tables["calibrated_sensor"].append(_calibration_row(calibs[name][0], sensor, C, K))
    return calibs


def _calibration_row(calib: str, sensor: str, C: np.ndarray, K: list) -> dict:
    """A ``calibrated_sensor`` row: the sensor's pose ``C`` (4, 4) on the vehicle, its camera matrix ``K``
    (3 x 3 lists; empty for a LiDAR)."""
    row = {"token": calib, "sensor_token": sensor, "camera_intrinsic": K}
    return {**row, "translation": C[:3, 3].tolist(), "rotation": matrix_quaternion(C)}


def _lidar_calibration(tables: dict[str, list], token: _Tokens) -> str:
    """The LIDAR_TOP ``sensor`` and ``calibrated_sensor`` rows (the mount :data:`NUSCENES_EGO_T_LIDAR`); the
    calibration token."""
    sensor, calib = token(), token()
    tables["sensor"].append({"token": sensor, "channel": LIDAR, "modality": "lidar"})
    tables["calibrated_sensor"].append(_calibration_row(calib, sensor, NUSCENES_EGO_T_LIDAR, []))
    return calib


def _key_frame(token: _Tokens, frame: dict, pose_tok: str, calib: str, ts: int, filename: str, hw=(0, 0)):
    """A key-frame ``sample_data`` row of ``frame``'s sample (``fileformat`` from the file's suffix)."""
    return {
        "token": token(),
        "sample_token": frame["sample"],
        "ego_pose_token": pose_tok,
        "calibrated_sensor_token": calib,
        "timestamp": ts,
        "fileformat": "pcd" if filename.endswith(".pcd.bin") else "jpg",
        "is_key_frame": True,
        "height": int(hw[0]),
        "width": int(hw[1]),
        "filename": filename,
        "prev": "",
        "next": "",
    }


def _lidar_rows(root: Path, tables: dict, token: _Tokens, frame: dict, scene, calib: str) -> None:
    """The LIDAR_TOP sweep of ``scene`` (``.pcd.bin``), its ``ego_pose`` and key-frame ``sample_data`` at the
    key frame's own time and pose."""
    pose_tok, ts = token(), frame["t_us"]
    tables["ego_pose"].append(_pose_record(pose_tok, frame["pose"], ts))
    filename = f"samples/{LIDAR}/n000-{LOCATION}-{frame['scene_name']}__{LIDAR}__{ts}.pcd.bin"
    atomic_write_bytes(root / filename, nuscenes_sweep_bytes(scene))
    tables["sample_data"].append(_key_frame(token, frame, pose_tok, calib, ts, filename))


def _camera_rows(root: Path, tables: dict, token: _Tokens, frame: dict, images, calibs: dict, quality: int):
    """Each camera's JPEG, ``ego_pose`` and key-frame ``sample_data`` of one sample (``frame``: ``sample``,
    ``t_us``, ``pose``, ``scene_name``)."""
    for c, (cam, (calib, drift)) in enumerate(calibs.items()):
        ts = frame["t_us"] + c * CAMERA_DELAY_US
        pose_tok = token()
        tables["ego_pose"].append(_pose_record(pose_tok, frame["pose"] @ drift, ts))
        filename = f"samples/{cam}/n000-{LOCATION}-{frame['scene_name']}__{cam}__{ts}.jpg"
        ok, buf = cv2.imencode(
            ".jpg", cv2.cvtColor(images[c], cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, int(quality)]
        )
        if not ok:  # pragma: no cover - OpenCV failure
            raise ValueError(f"export: JPEG encoding failed for {filename}")
        atomic_write_bytes(root / filename, buf.tobytes())
        tables["sample_data"].append(_key_frame(token, frame, pose_tok, calib, ts, filename, images[c].shape))


class _Writer:
    """The tables, the map and the clock of one export (scenes 400 m apart in the map, 0.5 s apart)."""

    def __init__(self, root: Path, seed: int, quality: int) -> None:
        self.root, self.quality = root, int(quality)
        self.token = _Tokens(f"synthroad-{seed}")
        self.rng = np.random.default_rng(seed)
        self.tables: dict[str, list] = {k: [] for k in (*_WRITTEN_TABLES, *_EMPTY_TABLES)}
        self.maps = _MapWriter(self.token)
        self.calibs: dict[str, tuple[str, np.ndarray]] = {}
        self.lidar_calib = ""
        self.placed = 0  # samples written so far (their place in the map)
        self.ticks = 0  # key frames written so far (their place on the clock, 0.5 s apart)

    def scene(self, ds: SynthRoad, split: str, name: str, idx: list[int]) -> None:
        """One scene (and its log) of the samples ``idx`` of ``ds``."""
        log_tok, scene_tok = self.token(), self.token()
        self.tables["log"].append(
            {
                "token": log_tok,
                "logfile": f"synthroad-{split}-{name}",
                "vehicle": "synthroad",
                "date_captured": "2026-12-16",
                "location": LOCATION,
            }
        )
        tokens = [self.token() for _ in range(len(idx) * frames_per_sample(ds))]
        j = 0
        for i in idx:
            yaw = float(self.rng.uniform(-math.pi, math.pi))
            pose = pose_matrix_2d(1000.0 + _SCENE_SPACING_M * self.placed, 2000.0, yaw)
            self.placed += 1
            scene, frames = sample_frames(ds, i)
            self.maps.add_scene(scene, pose)
            for images, sample_T_frame, seen in frames:
                stok, t_us = tokens[j], _T0_US + self.ticks * 500_000
                prev, nxt = tokens[j - 1] if j > 0 else "", tokens[j + 1] if j + 1 < len(tokens) else ""
                self.tables["sample"].append(
                    {"token": stok, "timestamp": t_us, "scene_token": scene_tok, "prev": prev, "next": nxt}
                )
                frame = {"sample": stok, "t_us": t_us, "pose": pose @ sample_T_frame, "scene_name": name}
                _camera_rows(self.root, self.tables, self.token, frame, images, self.calibs, self.quality)
                _lidar_rows(self.root, self.tables, self.token, frame, seen, self.lidar_calib)
                j, self.ticks = j + 1, self.ticks + 1
        self.tables["scene"].append(
            {
                "token": scene_tok,
                "log_token": log_tok,
                "nbr_samples": len(tokens),
                "first_sample_token": tokens[0],
                "last_sample_token": tokens[-1],
                "name": name,
                "description": f"SynthRoad {split} samples {idx[0]}-{idx[-1]} (dataset seed {ds.seed})",
            }
        )

    def write(self, vdir: Path) -> None:
        """The tables under ``vdir`` and the map expansion, each file atomically."""
        self.tables["map"].append(
            {
                "token": self.token(),
                "log_tokens": [r["token"] for r in self.tables["log"]],
                "category": "semantic_prior",
                "filename": f"maps/{LOCATION}.png",
            }
        )
        for name, rows in self.tables.items():
            atomic_write_json(vdir / f"{name}.json", rows, indent=None)
        atomic_write_json(
            self.root / "maps" / "expansion" / f"{LOCATION}.json",
            {"version": "1.3", "canvas_edge": [1e5, 1e5], **self.maps.layers},
            indent=None,
        )


def export_nuscenes(
    out: str | Path,
    datasets: Mapping[str, SynthRoad],
    version: str = "v1.0-mini",
    seed: int = 0,
    jpeg_quality: int = 95,
    overwrite: bool = False,
    split_scheme: str = "official",
) -> dict:
    """Write SynthRoad splits as a nuScenes root at ``out`` (module docstring).

    Args:
        out: the root to write (``<out>/<version>/``, ``<out>/samples/``, ``<out>/maps/expansion/``).
        datasets: ``{"train": SynthRoad, "val": SynthRoad}`` (either may be missing), all of one rig of the
            six nuScenes cameras.
        version: ``v1.0-mini`` or ``v1.0-trainval`` (which official scene names are used).
        seed: seed of the scene poses in the map.
        jpeg_quality: OpenCV JPEG quality (1..100).
        overwrite: replace an existing ``<out>/<version>``.
        split_scheme: ``official`` (scene names from the version's official lists) or ``disjoint`` (from
            the disjoint ``train`` / ``val`` lists).

    Returns:
        ``{"root", "version", "scenes": {split: [names]}, "samples": {split: count}}``.
    """
    from safemap_geo.data.real.nuscenes import CAMERAS

    root = Path(out)
    vdir = root / version
    _check_request(version, jpeg_quality, datasets, vdir, overwrite)
    writer = _Writer(root, seed, jpeg_quality)
    rig = None
    summary: dict = {"root": str(root), "version": version, "scenes": {}, "samples": {}}
    for split, ds in datasets.items():
        if tuple(ds.rig.names) != CAMERAS:
            raise ValueError(
                f"export: the rig must have the nuScenes cameras {list(CAMERAS)}, got {list(ds.rig.names)}"
            )
        if rig is None:
            rig = ds.rig
            writer.calibs = _rig_rows(rig, writer.tables, writer.token)
            writer.lidar_calib = _lidar_calibration(writer.tables, writer.token)
        elif ds.rig.fingerprint() != rig.fingerprint():
            raise ValueError("export: every split must use the same rig and image size")
        names = _scene_names(split_scheme, version, split)
        n = len(ds)
        per = max(1, math.ceil(n / len(names)))
        summary["scenes"][split], summary["samples"][split] = [], n
        for k in range(0, n, per):
            writer.scene(ds, split, names[k // per], list(range(k, min(n, k + per))))
            summary["scenes"][split].append(names[k // per])
    writer.write(vdir)
    return summary
