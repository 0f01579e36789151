"""SynthRoad written as Argoverse 2 sensor logs (``safemap-export format=av2``; pyarrow, the ``[av2]`` extra).

Each SynthRoad sample becomes one log ``<out>/<split>/<log id>/`` at its own seeded city pose: the calibration
feathers, ``city_SE3_egovehicle.feather``, a ``map/log_map_archive_*.json`` built from the scene's geometry,
and one JPEG per ring camera. The front centre camera is portrait as in Argoverse 2 (rendered with the
landscape cameras' focal length at the transposed size); the other six keep the data set's image size.
The log has two lidar sweeps: the key sweep, whose seven images lie 0-18 ms after it, and one 100 ms later
without images (the loader drops and counts it). As in a real log, each image has its own ego pose (the
vehicle drifts a few centimetres between the sweep and the exposure) and the camera extrinsics are relative
to that pose.

Map: each divider is stored as the painted boundary of two lane segments (once as a left and once as a
right boundary, the segments' other boundaries unpainted, ``NONE``), so the loader's de-duplication is
exercised; crossings as their two long edges; the road area as hole-free drivable areas (a polygon with a
hole is cut through the hole).
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Mapping
from pathlib import Path

import cv2
import numpy as np
from shapely import ops
from shapely.geometry import LineString, MultiPolygon, Polygon

from safemap_geo.data.map_gt import pose_matrix_2d
from safemap_geo.data.real.argoverse2 import CAMERAS
from safemap_geo.data.real.base import matrix_quaternion
from safemap_geo.data.synthroad.dataset import SynthRoad
from safemap_geo.data.synthroad.render import SceneRenderer
from safemap_geo.geometry import CameraRig
from safemap_geo.utils.io import atomic_open, atomic_write_bytes, atomic_write_json

__all__ = ["export_av2"]

_T0_NS = 315_969_000_000_000_000
_CAMERA_DELAY_NS = 3_000_000
_MARKS = {"double": "DOUBLE_SOLID_YELLOW", "solid": "SOLID_WHITE", "dashed": "DASHED_WHITE"}


def _write_feather(path: Path, columns: dict) -> None:
    import pyarrow as pa
    import pyarrow.feather as feather

    with atomic_open(path, "wb") as f:
        feather.write_feather(pa.table(columns), f)


def _pose_columns(Ts: list[np.ndarray]) -> dict[str, list[float]]:
    qs = [matrix_quaternion(T) for T in Ts]
    cols = {k: [q[i] for q in qs] for i, k in enumerate(("qw", "qx", "qy", "qz"))}
    cols.update({k: [float(T[i, 3]) for T in Ts] for i, k in enumerate(("tx_m", "ty_m", "tz_m"))})
    return cols


def _hole_free(poly: Polygon) -> list[Polygon]:
    """Polygons without holes whose union is ``poly`` (cut vertically through each hole)."""
    if not poly.interiors:
        return [poly]
    cx = poly.interiors[0].centroid.x
    _, y0, _, y1 = poly.bounds
    parts = ops.split(poly, LineString([(cx, y0 - 1.0), (cx, y1 + 1.0)]))
    return [q for part in parts.geoms if isinstance(part, Polygon) for q in _hole_free(part)]


def _points(pts: np.ndarray) -> list[dict]:
    return [{"x": float(x), "y": float(y), "z": 0.0} for x, y in pts]


def _map_json(scene, city_T_ego: np.ndarray) -> dict:
    R, t = city_T_ego[:2, :2], city_T_ego[:2, 3]

    def to_city(pts) -> np.ndarray:
        return np.asarray(pts, dtype=np.float64) @ R.T + t

    lanes, crossings, areas = {}, {}, {}
    n = 0
    for d in scene.dividers:
        line = to_city(d.pts)
        normal = R @ np.array([0.0, 3.0])
        mark = _MARKS.get(d.style, "SOLID_WHITE")
        for left, right, left_mark, right_mark in (
            (line, line - normal, mark, "NONE"),
            (line + normal, line, "NONE", mark),
        ):
            n += 1
            lanes[str(n)] = {
                "id": n,
                "is_intersection": False,
                "lane_type": "VEHICLE",
                "left_lane_boundary": _points(left),
                "right_lane_boundary": _points(right),
                "left_lane_mark_type": left_mark,
                "right_lane_mark_type": right_mark,
                "successors": [],
                "predecessors": [],
                "left_neighbor_id": None,
                "right_neighbor_id": None,
            }
    for c in scene.crossings:
        n += 1
        ring = to_city(c)
        crossings[str(n)] = {"id": n, "edge1": _points(ring[[0, 1]]), "edge2": _points(ring[[3, 2]])}
    area = scene.road_area
    polys = (
        [area] if isinstance(area, Polygon) else list(area.geoms) if isinstance(area, MultiPolygon) else []
    )
    for p in polys:
        for q in _hole_free(p):
            n += 1
            areas[str(n)] = {"id": n, "area_boundary": _points(to_city(np.asarray(q.exterior.coords)[:-1]))}
    return {"lane_segments": lanes, "pedestrian_crossings": crossings, "drivable_areas": areas}


def _portrait(rig: CameraRig) -> CameraRig:
    """The front centre camera at the transposed (portrait) size, focal length kept."""
    i = rig.index("ring_front_center")
    h, w = rig.image_size
    K = rig.intrinsics[i : i + 1].double().clone()
    K[0, 0, 2], K[0, 1, 2] = (h - 1) / 2, (w - 1) / 2
    return CameraRig(("ring_front_center",), K, rig.ego_T_cam[i : i + 1].double(), (w, h))


def export_av2(
    out: str | Path,
    datasets: Mapping[str, SynthRoad],
    seed: int = 0,
    jpeg_quality: int = 95,
    overwrite: bool = False,
) -> dict:
    """Write SynthRoad splits as Argoverse 2 sensor logs under ``out/<split>/`` (module docstring).

    Returns:
        ``{"root", "logs": {split: [log ids]}, "samples": {split: count}}``.
    """
    if not 1 <= int(jpeg_quality) <= 100:
        raise ValueError(f"export: jpeg_quality must be in [1, 100], got {jpeg_quality}")
    root = Path(out)
    rng = np.random.default_rng(seed)
    summary: dict = {"root": str(root), "logs": {}, "samples": {}}
    g = 0
    for split, ds in datasets.items():
        if split not in ("train", "val", "test"):
            raise ValueError(f"export: split {split!r} cannot be exported; use train, val or test")
        if tuple(ds.rig.names) != CAMERAS:
            raise ValueError(
                f"export: the rig must have the Argoverse 2 ring cameras {list(CAMERAS)}, got "
                f"{list(ds.rig.names)} (use rig=argoverse2)"
            )
        sdir = root / split
        if sdir.exists() and any(sdir.iterdir()) and not overwrite:
            raise ValueError(f"export: {sdir} exists and is not empty (pass overwrite=true to replace it)")
        portrait = SceneRenderer(_portrait(ds.rig), **ds.render_options)
        front = ds.rig.index("ring_front_center")
        summary["logs"][split], summary["samples"][split] = [], len(ds)
        for i in range(len(ds)):
            h = hashlib.md5(f"synthroad-av2-{seed}-{split}-{i}".encode()).hexdigest()
            log_id = f"{h[:8]}-{h[8:12]}-{h[12:16]}-{h[16:20]}-{h[20:32]}"
            d = sdir / log_id
            t0 = _T0_NS + g * 1_000_000_000
            city_T_ego = pose_matrix_2d(1000.0 + 400.0 * g, -3000.0, float(rng.uniform(-math.pi, math.pi)))
            g += 1
            images, _, _, scene = ds.render_uint8(i)
            scene = scene if scene is not None else ds.scene(i)
            images = list(images)
            images[front] = portrait.render(scene)[0]
            drifts = [pose_matrix_2d(0.03 * c, 0.0, math.radians(0.05 * c)) for c in range(len(CAMERAS))]
            stamps = [t0 + c * _CAMERA_DELAY_NS for c in range(len(CAMERAS))]
            for c, cam in enumerate(CAMERAS):
                ok, buf = cv2.imencode(
                    ".jpg",
                    cv2.cvtColor(images[c], cv2.COLOR_RGB2BGR),
                    [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)],
                )
                if not ok:  # pragma: no cover
                    raise ValueError(f"export: JPEG encoding failed for {log_id} {cam}")
                atomic_write_bytes(d / "sensors" / "cameras" / cam / f"{stamps[c]}.jpg", buf.tobytes())
            for t in (t0, t0 + 100_000_000):
                _write_feather(
                    d / "sensors" / "lidar" / f"{t}.feather",
                    {
                        "x": np.zeros(0, np.float32),
                        "y": np.zeros(0, np.float32),
                        "z": np.zeros(0, np.float32),
                    },
                )
            K = ds.rig.intrinsics.double().numpy()
            Kp = _portrait(ds.rig).intrinsics[0].double().numpy()
            sizes = [(img.shape[1], img.shape[0]) for img in images]
            Ks = [Kp if c == front else K[c] for c in range(len(CAMERAS))]
            _write_feather(
                d / "calibration" / "intrinsics.feather",
                {
                    "sensor_name": list(CAMERAS),
                    "fx_px": [k[0, 0] for k in Ks],
                    "fy_px": [k[1, 1] for k in Ks],
                    "cx_px": [k[0, 2] for k in Ks],
                    "cy_px": [k[1, 2] for k in Ks],
                    "k1": [0.0] * 7,
                    "k2": [0.0] * 7,
                    "k3": [0.0] * 7,
                    "width_px": [s[0] for s in sizes],
                    "height_px": [s[1] for s in sizes],
                },
            )
            extr = [
                np.linalg.inv(drifts[c]) @ ds.rig.ego_T_cam[c].double().numpy() for c in range(len(CAMERAS))
            ]
            _write_feather(
                d / "calibration" / "egovehicle_SE3_sensor.feather",
                {"sensor_name": list(CAMERAS), **_pose_columns(extr)},
            )
            times = [t0, *stamps[1:], t0 + 100_000_000]
            poses = [city_T_ego, *(city_T_ego @ drifts[c] for c in range(1, len(CAMERAS))), city_T_ego]
            _write_feather(d / "city_SE3_egovehicle.feather", {"timestamp_ns": times, **_pose_columns(poses)})
            atomic_write_json(
                d / "map" / f"log_map_archive_{log_id}____SYNTHROAD_city_00000.json",
                _map_json(scene, city_T_ego),
                indent=None,
            )
            summary["logs"][split].append(log_id)
    return summary
