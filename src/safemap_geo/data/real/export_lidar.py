"""LiDAR sweeps of SynthRoad scenes for the exporters: a simple spinning LiDAR cast against the scene's
surfaces (the ground plane ``z = 0`` and the occluders' quads, :mod:`~safemap_geo.data.synthroad.occluders`).

The pattern: :data:`BEAMS` beams at elevations evenly spaced over :data:`ELEVATION_DEG` (a 32-beam sensor's
span, as nuScenes' LIDAR_TOP), each fired at :data:`AZIMUTHS` azimuths per turn about the sensor's own z
axis. A ray returns the nearest surface it meets within :data:`MAX_RANGE_M`, else nothing.

Written as each format stores a sweep: nuScenes' LIDAR_TOP ``.pcd.bin`` (float32 x, y, z, intensity, ring
index per point in the sensor frame; the sensor mounted at :data:`NUSCENES_EGO_T_LIDAR`, turned -90 degrees
about z and pitched 1 degree as nuScenes' is, so the readers' frame transform is exercised) and Argoverse 2's
sweep feather (x, y, z in the ego frame, intensity, laser_number, offset_ns; cast from
:data:`AV2_EGO_T_LIDAR`). Intensity is a constant :data:`INTENSITY` (SynthRoad has no reflectance).
"""

from __future__ import annotations

import numpy as np

from safemap_geo.data.synthroad.occluders import scene_faces
from safemap_geo.data.synthroad.scene import Scene

__all__ = [
    "AV2_EGO_T_LIDAR",
    "AZIMUTHS",
    "BEAMS",
    "ELEVATION_DEG",
    "INTENSITY",
    "MAX_RANGE_M",
    "NUSCENES_EGO_T_LIDAR",
    "av2_sweep_columns",
    "cast_rays",
    "lidar_mount",
    "nuscenes_sweep_bytes",
    "spin_rays",
    "synthroad_sweep",
]

BEAMS = 32
AZIMUTHS = 1080
ELEVATION_DEG = (-30.67, 10.67)
MAX_RANGE_M = 80.0
INTENSITY = 50
_SWEEP_NS = 100_000_000  # one turn at 10 Hz


def lidar_mount(translation: tuple[float, ...], yaw_deg: float, pitch_deg: float = 0.0) -> np.ndarray:
    """``ego_T_lidar`` (4, 4): turned by ``yaw_deg`` about the ego z axis, then pitched by ``pitch_deg``
    about the turned y axis, at ``translation`` (m)."""
    y, p = np.radians(yaw_deg), np.radians(pitch_deg)
    Rz = np.array([[np.cos(y), -np.sin(y), 0.0], [np.sin(y), np.cos(y), 0.0], [0.0, 0.0, 1.0]])
    Ry = np.array([[np.cos(p), 0.0, np.sin(p)], [0.0, 1.0, 0.0], [-np.sin(p), 0.0, np.cos(p)]])
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = Rz @ Ry, translation
    return T


#: nuScenes' LIDAR_TOP mount: about 0.94 m ahead of the ego origin, 1.84 m up, x to the right, y forward
NUSCENES_EGO_T_LIDAR = lidar_mount((0.94, 0.0, 1.84), -90.0, 1.0)
#: the Argoverse 2 sweep's cast origin (the roof lidar), axes as the ego frame's
AV2_EGO_T_LIDAR = lidar_mount((1.35, 0.0, 1.95), 0.0)


def spin_rays(beams: int = BEAMS, azimuths: int = AZIMUTHS) -> tuple[np.ndarray, np.ndarray]:
    """``(directions (R, 3), beam index (R,))`` of one turn in the sensor frame, R = beams * azimuths,
    azimuth-major (each azimuth's beams in a row, lowest beam first)."""
    if int(beams) < 1 or int(azimuths) < 1:
        raise ValueError(f"spin_rays: beams and azimuths must be >= 1, got {beams}, {azimuths}")
    el = np.radians(np.linspace(*ELEVATION_DEG, int(beams)))
    az = np.arange(int(azimuths)) * (2.0 * np.pi / int(azimuths))
    a, e = np.meshgrid(az, el, indexing="ij")
    d = np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], axis=-1)
    return d.reshape(-1, 3), np.tile(np.arange(int(beams)), int(azimuths))


def _lower_to_face(t: np.ndarray, origin: np.ndarray, dirs: np.ndarray, quad: np.ndarray, normal: np.ndarray):
    """Lower the ranges ``t`` (R,) in place to where unit ``dirs`` (R, 3) from ``origin`` (3,) meet the convex
    quad (4, 3) of ``normal`` (3,) in front of the sensor, for the rays that meet it nearer."""
    denom = dirs @ normal
    num = float(normal @ (quad[0] - origin))
    with np.errstate(divide="ignore", invalid="ignore"):
        hit = num / denom
    cand = np.flatnonzero((np.abs(denom) > 1e-12) & (hit > 1e-6) & (hit < t))
    if cand.size == 0:
        return
    p = origin + hit[cand, None] * dirs[cand]  # (C, 3) on the quad's plane
    edges = np.roll(quad, -1, axis=0) - quad  # (4, 3)
    side = np.stack([np.cross(edges[k], p - quad[k]) @ normal for k in range(4)], axis=1)  # (C, 4)
    inside = (side >= -1e-9).all(axis=1) | (side <= 1e-9).all(axis=1)
    t[cand[inside]] = hit[cand[inside]]


def cast_rays(
    scene: Scene, origin: np.ndarray, dirs: np.ndarray, max_range: float = MAX_RANGE_M
) -> np.ndarray:
    """Range (R,) from the ego-frame ``origin`` (3,) along unit ego-frame ``dirs`` (R, 3) to the nearest of
    the ground plane and the scene's occluder faces; inf beyond ``max_range`` or where nothing is hit."""
    origin, dirs = np.asarray(origin, dtype=np.float64), np.asarray(dirs, dtype=np.float64)
    if origin.shape != (3,) or dirs.ndim != 2 or dirs.shape[1] != 3:
        raise ValueError(f"cast_rays: need origin (3,) and dirs (R, 3), got {origin.shape}, {dirs.shape}")
    if origin[2] <= 0:
        raise ValueError(f"cast_rays: the sensor must be above the ground, got z = {origin[2]}")
    with np.errstate(divide="ignore"):
        t = np.where(dirs[:, 2] < -1e-12, origin[2] / -dirs[:, 2], np.inf)
    if scene.vehicles or scene.poles or scene.facades:
        faces = scene_faces(scene)
        for quad, normal in zip(faces.faces, faces.normals):
            _lower_to_face(t, origin, dirs, quad, normal)
    return np.where(t <= max_range, t, np.inf)


def synthroad_sweep(scene: Scene, ego_T_lidar: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(points (P, 3) in the sensor frame, ray index (P,) into :func:`spin_rays`)`` of one turn of the
    LiDAR mounted at ``ego_T_lidar`` (4, 4) over ``scene`` (ego frame)."""
    T = np.asarray(ego_T_lidar, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"synthroad_sweep: ego_T_lidar must be (4, 4), got {T.shape}")
    dirs, _ = spin_rays()
    t = cast_rays(scene, T[:3, 3], dirs @ T[:3, :3].T)
    hit = np.flatnonzero(np.isfinite(t))
    return dirs[hit] * t[hit, None], hit


def nuscenes_sweep_bytes(scene: Scene) -> bytes:
    """A LIDAR_TOP ``.pcd.bin`` of ``scene``: float32 (x, y, z, intensity, ring index) per point in the
    sensor frame of :data:`NUSCENES_EGO_T_LIDAR`."""
    pts, ray = synthroad_sweep(scene, NUSCENES_EGO_T_LIDAR)
    rows = np.column_stack([pts, np.full(len(pts), float(INTENSITY)), ray % BEAMS]).astype("<f4")
    return rows.tobytes()


def av2_sweep_columns(scene: Scene) -> dict[str, np.ndarray]:
    """An Argoverse 2 sweep of ``scene``: the columns x, y, z (float32, ego frame), intensity and
    laser_number (uint8) and offset_ns (uint32, the azimuth's time within the turn)."""
    pts, ray = synthroad_sweep(scene, AV2_EGO_T_LIDAR)
    ego = pts @ AV2_EGO_T_LIDAR[:3, :3].T + AV2_EGO_T_LIDAR[:3, 3]
    cols = {k: ego[:, i].astype(np.float32) for i, k in enumerate("xyz")}
    cols["intensity"] = np.full(len(ego), INTENSITY, dtype=np.uint8)
    cols["laser_number"] = (ray % BEAMS).astype(np.uint8)
    cols["offset_ns"] = ((ray // BEAMS) * (_SWEEP_NS // AZIMUTHS)).astype(np.uint32)
    return cols
