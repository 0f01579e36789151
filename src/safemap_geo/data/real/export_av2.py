"""SynthRoad written as Argoverse 2 sensor logs (``safemap-export format=av2``; pyarrow, the ``[av2]`` extra).

Each SynthRoad sample becomes one log ``<out>/<split>/<log id>/`` at its own seeded city pose (the log ids
are hashes, or with ``split_scheme="disjoint"`` the first ids of the split's disjoint list, so that scheme
selects them): the calibration feathers, ``city_SE3_egovehicle.feather``, a ``map/log_map_archive_*.json``
built from the scene's geometry, and one JPEG per ring camera. The front centre camera is portrait as in
Argoverse 2 (rendered with the landscape cameras' focal length at the transposed size); the other six keep
the data set's image size.
The log has two lidar sweeps: the key sweep, whose seven images lie 0-18 ms after it, and one 100 ms later
without images (the loader drops and counts it), each cast against the scene in the ego frame
(:mod:`~safemap_geo.data.real.export_lidar`); a
:class:`~safemap_geo.data.synthroad.sequence.SynthRoadSequence` sample's log has one key sweep per key frame,
0.5 s apart, its previous frames first (:mod:`~safemap_geo.data.real.export_frames`), then that sweep. As in
a real log, each image has its own ego pose (the vehicle drifts a few centimetres between the sweep and the
exposure) and the camera extrinsics are relative to that pose.

Map: each divider is cut into up to three consecutive pieces, each stored as the painted boundary of two lane
segments (once as a left and once as a right boundary, the segments' other boundaries unpainted, ``NONE``),
so the loader's divider clean-up (repeated lines, pieces joined) is exercised; crossings as their two long
edges; the road area as hole-free drivable areas (a polygon with a hole is cut through the hole).
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Mapping
from pathlib import Path

import cv2
import numpy as np
from shapely import ops
from shapely.geometry import LineString, Polygon

from safemap_geo.data.map_gt import pose_matrix_2d
from safemap_geo.data.real.argoverse2 import CAMERAS
from safemap_geo.data.real.base import matrix_quaternion
from safemap_geo.data.real.export_frames import sample_frames
from safemap_geo.data.real.export_lidar import av2_sweep_columns
from safemap_geo.data.real.export_nuscenes import road_polygons
from safemap_geo.data.real.feather import write_feather
from safemap_geo.data.real.splits import check_split_scheme, split_lists
from safemap_geo.data.synthroad.dataset import SynthRoad
from safemap_geo.data.synthroad.render import SceneRenderer
from safemap_geo.geometry import CameraRig
from safemap_geo.geometry.bev_grid import WINDOW
from safemap_geo.utils.io import atomic_write_bytes, atomic_write_json

__all__ = ["export_av2"]

_T0_NS = 315_969_000_000_000_000
_CAMERA_DELAY_NS = 3_000_000
_SWEEP_NS = 100_000_000  # lidar at 10 Hz
_FRAME_NS = 500_000_000  # key frames of a sequence sample, as nuScenes key frames
_K_COLUMNS = {"fx_px": (0, 0), "fy_px": (1, 1), "cx_px": (0, 2), "cy_px": (1, 2)}
_SEGMENTS_PER_LINE = 3
_CUT_MARGIN_M = 5.0
_CUT_GAP_M = 3.0
_MARKS = {"double": "DOUBLE_SOLID_YELLOW", "solid": "SOLID_WHITE", "dashed": "DASHED_WHITE"}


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


def _segment_pieces(pts: np.ndarray, pieces: int = _SEGMENTS_PER_LINE) -> list[np.ndarray]:
    """An ego-frame polyline (P, 2) cut at vertices into up to ``pieces`` consecutive pieces sharing their
    joint vertex (a long line stored across several lane segments, as in Argoverse 2).

    The cuts lie :data:`_CUT_MARGIN_M` inside the default GT window and at least :data:`_CUT_GAP_M` (arc) from
    the line's ends and from each other, so no piece is cut short by the window: the repeated-line rule would
    drop a line that touches a shorter piece kept before it (:mod:`~safemap_geo.data.map_cleanup`).
    """
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    (x0, x1), (y0, y1) = WINDOW
    m = _CUT_MARGIN_M
    inside = (pts[:, 0] > x0 + m) & (pts[:, 0] < x1 - m) & (pts[:, 1] > y0 + m) & (pts[:, 1] < y1 - m)
    ok = np.flatnonzero(inside & (s >= _CUT_GAP_M) & (s <= s[-1] - _CUT_GAP_M))
    cuts: list[int] = []
    if len(ok):
        lo, hi = s[ok[0]], s[ok[-1]]
        for k in range(1, pieces):
            i = int(ok[np.argmin(np.abs(s[ok] - (lo + (hi - lo) * k / pieces)))])
            if not cuts or s[i] - s[cuts[-1]] >= _CUT_GAP_M:
                cuts.append(i)
    bounds = [0, *cuts, len(pts) - 1]
    return [pts[i : j + 1] for i, j in zip(bounds[:-1], bounds[1:])]


def _lane_pair(line: np.ndarray, offset: np.ndarray, mark: str, first_id: int) -> list[dict]:
    """Two lane segments sharing ``line`` as a painted boundary: the left boundary of one and the right of
    the other; their other boundaries (``line`` moved by ``offset``) unpainted."""
    lanes = []
    for k, (left, right, left_mark, right_mark) in enumerate(
        ((line, line - offset, mark, "NONE"), (line + offset, line, "NONE", mark))
    ):
        lanes.append(
            {
                "id": first_id + k,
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
        )
    return lanes


def _map_json(scene, city_T_ego: np.ndarray) -> dict:
    R, t = city_T_ego[:2, :2], city_T_ego[:2, 3]

    def to_city(pts) -> np.ndarray:
        return np.asarray(pts, dtype=np.float64) @ R.T + t

    lanes, crossings, areas = {}, {}, {}
    n = 0
    offset = R @ np.array([0.0, 3.0])
    for d in scene.dividers:
        for piece in (to_city(p) for p in _segment_pieces(np.asarray(d.pts, dtype=np.float64))):
            for lane in _lane_pair(piece, offset, _MARKS.get(d.style, "SOLID_WHITE"), n + 1):
                lanes[str(lane["id"])] = lane
            n += 2
    for c in scene.crossings:
        n += 1
        ring = to_city(c)
        crossings[str(n)] = {"id": n, "edge1": _points(ring[[0, 1]]), "edge2": _points(ring[[3, 2]])}
    for p in road_polygons(scene):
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


def _log_id(seed: int, split: str, i: int) -> str:
    h = hashlib.md5(f"synthroad-av2-{seed}-{split}-{i}".encode()).hexdigest()
    return f"{h[:8]}-{h[8:12]}-{h[12:16]}-{h[16:20]}-{h[20:32]}"


def _listed_log_ids(split_scheme: str, sizes: dict[str, int]) -> dict[str, tuple[str, ...]]:
    """The disjoint lists' log ids per split (empty for ``official``, whose ids are hashes); ValueError for a
    split without a list or with more samples than it has ids."""
    if check_split_scheme(split_scheme) == "official":
        return {}
    lists = split_lists("av2", split_scheme)
    for split, n in sizes.items():
        if split not in lists or n > len(lists[split]):
            have = len(lists.get(split, ()))
            raise ValueError(f"export: the {split_scheme} list of split {split!r} names {have} logs, not {n}")
    return lists


def _write_sweep(d: Path, t: int, scene) -> None:
    """The lidar sweep at ``t`` (its name is the sample clock) cast against ``scene`` in its ego frame."""
    write_feather(d / "sensors" / "lidar" / f"{t}.feather", av2_sweep_columns(scene))


def _write_images(d: Path, images: list[np.ndarray], stamps: list[int], quality: int) -> None:
    """The seven JPEGs of one key frame at their stamps."""
    for c, cam in enumerate(CAMERAS):
        ok, buf = cv2.imencode(
            ".jpg", cv2.cvtColor(images[c], cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, int(quality)]
        )
        if not ok:  # pragma: no cover
            raise ValueError(f"export: JPEG encoding failed for {d.name} {cam}")
        atomic_write_bytes(d / "sensors" / "cameras" / cam / f"{stamps[c]}.jpg", buf.tobytes())


def _write_calibration(
    d: Path, rig: CameraRig, sizes: list[tuple[int, int]], drifts: list[np.ndarray]
) -> None:
    """The intrinsics (the front centre camera portrait) and the extrinsics relative to each image's pose."""
    front = rig.index("ring_front_center")
    K = rig.intrinsics.double().numpy()
    Kp = _portrait(rig).intrinsics[0].double().numpy()
    Ks = [Kp if c == front else K[c] for c in range(len(CAMERAS))]
    zeros = [0.0] * len(CAMERAS)
    intrinsics = {
        "sensor_name": list(CAMERAS),
        **{k: [m[i, j] for m in Ks] for k, (i, j) in _K_COLUMNS.items()},
        **{k: zeros for k in ("k1", "k2", "k3")},
        "width_px": [s[0] for s in sizes],
        "height_px": [s[1] for s in sizes],
    }
    write_feather(d / "calibration" / "intrinsics.feather", intrinsics)
    extr = [np.linalg.inv(drifts[c]) @ rig.ego_T_cam[c].double().numpy() for c in range(len(CAMERAS))]
    write_feather(
        d / "calibration" / "egovehicle_SE3_sensor.feather",
        {"sensor_name": list(CAMERAS), **_pose_columns(extr)},
    )


def _export_log(
    d: Path, ds: SynthRoad, i: int, portrait: SceneRenderer, t0: int, yaw: float, place: int, quality: int
) -> None:
    """One SynthRoad sample as the log ``d`` at its city pose (module docstring)."""
    log_id = d.name
    city_T_ego = pose_matrix_2d(1000.0 + 400.0 * place, -3000.0, yaw)
    scene, frames = sample_frames(ds, i)
    drifts = [pose_matrix_2d(0.03 * c, 0.0, math.radians(0.05 * c)) for c in range(len(CAMERAS))]
    times, poses, sweeps = [], [], []
    for f, (images, sample_T_frame, seen) in enumerate(frames):
        tf, city_T_frame = t0 + f * _FRAME_NS, city_T_ego @ sample_T_frame
        images = list(images)
        images[ds.rig.index("ring_front_center")] = portrait.render(seen)[0]
        stamps = [tf + c * _CAMERA_DELAY_NS for c in range(len(CAMERAS))]
        _write_images(d, images, stamps, quality)
        if f == 0:
            _write_calibration(d, ds.rig, [(img.shape[1], img.shape[0]) for img in images], drifts)
        times += [tf, *stamps[1:]]
        poses += [city_T_frame, *(city_T_frame @ drifts[c] for c in range(1, len(CAMERAS)))]
        sweeps.append(tf)
        _write_sweep(d, tf, seen)
    times.append(sweeps[-1] + _SWEEP_NS)
    poses.append(poses[-len(CAMERAS)])
    _write_sweep(d, sweeps[-1] + _SWEEP_NS, seen)  # the vehicle stands: the last frame's scene
    write_feather(d / "city_SE3_egovehicle.feather", {"timestamp_ns": times, **_pose_columns(poses)})
    atomic_write_json(
        d / "map" / f"log_map_archive_{log_id}____SYNTHROAD_city_00000.json",
        _map_json(scene, city_T_ego),
        indent=None,
    )


def _check_split(root: Path, split: str, ds: SynthRoad, overwrite: bool) -> Path:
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
    return sdir


def export_av2(
    out: str | Path,
    datasets: Mapping[str, SynthRoad],
    seed: int = 0,
    jpeg_quality: int = 95,
    overwrite: bool = False,
    split_scheme: str = "official",
) -> dict:
    """Write SynthRoad splits as Argoverse 2 sensor logs under ``out/<split>/`` (module docstring); with
    ``split_scheme="disjoint"`` sample ``i`` of a split is the log named by entry ``i`` of its disjoint list.

    Returns:
        ``{"root", "logs": {split: [log ids]}, "samples": {split: count}}``.
    """
    if not 1 <= int(jpeg_quality) <= 100:
        raise ValueError(f"export: jpeg_quality must be in [1, 100], got {jpeg_quality}")
    names = _listed_log_ids(split_scheme, {k: len(v) for k, v in datasets.items()})
    root = Path(out)
    rng = np.random.default_rng(seed)
    summary: dict = {"root": str(root), "logs": {}, "samples": {}}
    g = 0
    for split, ds in datasets.items():
        sdir = _check_split(root, split, ds, overwrite)
        portrait = SceneRenderer(_portrait(ds.rig), **ds.render_options)
        summary["logs"][split], summary["samples"][split] = [], len(ds)
        for i in range(len(ds)):
            log_id = names[split][i] if names else _log_id(seed, split, i)
            yaw = float(rng.uniform(-math.pi, math.pi))
            _export_log(sdir / log_id, ds, i, portrait, _T0_NS + g * 1_000_000_000, yaw, g, jpeg_quality)
            g += 1
            summary["logs"][split].append(log_id)
    return summary
