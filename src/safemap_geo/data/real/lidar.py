"""Depth targets of the real data sets from the key frame's LiDAR points, SynthRoad's target shape and rule.

Files (:func:`read_lidar_points`):

- nuScenes ``samples/LIDAR_TOP/*.pcd.bin``: float32, 5 per point (x, y, z, intensity, ring index), in the
  LIDAR_TOP sensor frame; the record's ``ego_T_lidar`` (its ``calibrated_sensor`` composed through its
  ``sample_data`` ego pose into the key frame's ego frame) moves them into the ego frame.
- Argoverse 2 ``sensors/lidar/<timestamp_ns>.feather``: columns x, y, z (plus intensity, laser_number,
  offset_ns), already in the ego frame at the sweep's time (``ego_T_lidar`` is the identity).

Target (:func:`lidar_depth`): each ego-frame point moved into every camera (kornia's ``transform_points``)
and projected with the camera matrix of the returned image size (:func:`~safemap_geo.geometry.projection.
project_camera_points`); a point counts when its camera z exceeds :data:`NEAR_M` and it lands inside the
image content (the padding of a fitted image excluded). Its pixel ``(round(u), round(v))`` (the pixel-centre
rule) lies in the ``stride x stride`` cell that takes the minimum depth, BEVDepth's rule as SynthRoad's
(:func:`~safemap_geo.data.depth_targets.scatter_min_depth`); float16, capped, 0 where no point lands.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import torch
from kornia.geometry.linalg import inverse_transformation, transform_points

from safemap_geo.data.depth_targets import DEPTH_STRIDE, scatter_min_depth, to_target
from safemap_geo.data.real.feather import check_feather, read_feather
from safemap_geo.data.real.images import image_scales
from safemap_geo.geometry.projection import project_camera_points

__all__ = [
    "LIDAR_FORMATS",
    "NEAR_M",
    "NUSCENES_POINT_FLOATS",
    "check_lidar_file",
    "depth_shape",
    "lidar_depth",
    "read_lidar_points",
    "record_depth",
]

#: the LiDAR file format of each real source (the index's ``format``)
LIDAR_FORMATS: tuple[str, ...] = ("nuscenes", "av2")
#: float32 values per point of a nuScenes ``.pcd.bin`` (x, y, z, intensity, ring index)
NUSCENES_POINT_FLOATS = 5
#: points at camera z (m) at or below this are dropped (behind or at the camera)
NEAR_M = 0.1


def _check_format(fmt: str) -> str:
    if fmt not in LIDAR_FORMATS:
        raise ValueError(f"LiDAR: unknown format {fmt!r}; valid formats are {list(LIDAR_FORMATS)}")
    return fmt


def check_lidar_file(path: Path, fmt: str) -> str | None:
    """None when the LiDAR file at ``path`` looks whole, else the problem (``missing`` / ``corrupt``): a
    nuScenes file must be a non-empty whole number of points (20 bytes each), an Argoverse 2 file a feather
    file (:func:`~safemap_geo.data.real.feather.check_feather`). Reads at most 12 bytes."""
    if _check_format(fmt) == "av2":
        return check_feather(path)
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        return "missing"
    except OSError:
        return "corrupt"
    return None if size > 0 and size % (4 * NUSCENES_POINT_FLOATS) == 0 else "corrupt"


def _read_nuscenes(path: Path) -> np.ndarray:
    problem = check_lidar_file(path, "nuscenes")
    if problem is not None:
        size = 4 * NUSCENES_POINT_FLOATS
        detail = "" if problem == "missing" else f" (empty, or not a whole number of {size}-byte points)"
        raise ValueError(f"LiDAR file {path}: {problem}{detail}")
    return np.fromfile(path, dtype="<f4").reshape(-1, NUSCENES_POINT_FLOATS)[:, :3]


def _read_av2(path: Path) -> np.ndarray:
    cols = read_feather(path)
    missing = [k for k in ("x", "y", "z") if k not in cols]
    if missing:
        raise ValueError(f"LiDAR file {path}: lacks the columns {missing}")
    return np.stack([np.asarray(cols[k], dtype=np.float32) for k in ("x", "y", "z")], axis=1)


def read_lidar_points(path: Path, fmt: str, ego_T_lidar: np.ndarray | None = None) -> np.ndarray:
    """The finite points (P, 3) float64 of one LiDAR file of format ``fmt`` (``nuscenes`` / ``av2``), moved
    into the ego frame by ``ego_T_lidar`` (4, 4) when given.

    Raises:
        ValueError: an unknown format; a missing file, a nuScenes file that is no whole number of points or
            an unreadable feather without x, y, z (each naming the file).
    """
    pts = (_read_nuscenes if _check_format(fmt) == "nuscenes" else _read_av2)(Path(path)).astype(np.float64)
    pts = pts[np.isfinite(pts).all(axis=1)]
    if ego_T_lidar is None:
        return pts
    T = torch.as_tensor(np.asarray(ego_T_lidar, dtype=np.float64))
    if T.shape != (4, 4):
        raise ValueError(f"LiDAR: ego_T_lidar must be (4, 4), got {tuple(T.shape)}")
    return transform_points(T[None], torch.from_numpy(pts)[None])[0].numpy()


def depth_shape(image_size: Sequence[int], stride: int = DEPTH_STRIDE) -> tuple[int, int]:
    """``(ceil(H / s), ceil(W / s))``: the depth cells of an ``(H, W)`` image."""
    h, w = (int(v) for v in image_size)
    return -(-h // int(stride)), -(-w // int(stride))


def lidar_depth(
    points_ego: np.ndarray,
    ego_T_cam: np.ndarray,
    K: np.ndarray,
    image_size: Sequence[int],
    content: np.ndarray | None = None,
    stride: int = DEPTH_STRIDE,
    near: float = NEAR_M,
) -> np.ndarray:
    """Depth targets (N, ceil(H / s), ceil(W / s)) float16 of ego-frame points (P, 3) in N cameras
    (``ego_T_cam`` (N, 4, 4), ``K`` (N, 3, 3) for images of ``image_size`` (H, W)); ``content`` (N, 2) int,
    each image's ``(w, h)`` content size at the top left (None: the whole image). Module docstring.

    Raises:
        ValueError: shapes that do not fit, a stride below 1 or a negative near limit.
    """
    pts = np.asarray(points_ego, dtype=np.float64)
    ego_T_cam, K = np.asarray(ego_T_cam, dtype=np.float64), np.asarray(K, dtype=np.float64)
    n = ego_T_cam.shape[0] if ego_T_cam.ndim == 3 else 0
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"lidar_depth: points must be (P, 3), got {pts.shape}")
    if n == 0 or ego_T_cam.shape != (n, 4, 4) or K.shape != (n, 3, 3):
        raise ValueError(
            f"lidar_depth: need ego_T_cam (N, 4, 4) and K (N, 3, 3), got {ego_T_cam.shape}, {K.shape}"
        )
    if isinstance(stride, bool) or int(stride) != stride or stride < 1 or not near >= 0:
        raise ValueError(f"lidar_depth: stride must be an integer >= 1 and near >= 0, got {stride!r}, {near}")
    h, w = (int(v) for v in image_size)
    wh = np.tile([w, h], (n, 1)) if content is None else np.asarray(content, dtype=np.int64)
    if wh.shape != (n, 2) or (wh < 0).any() or (wh > [w, h]).any():
        raise ValueError(f"lidar_depth: content must be (N, 2) sizes within {w} x {h}, got {wh.tolist()}")
    pooled = np.full((n, *depth_shape((h, w), stride)), np.inf, dtype=np.float32)
    cam_T_ego = inverse_transformation(torch.from_numpy(ego_T_cam))
    points = torch.from_numpy(pts)
    for i in range(n if len(pts) else 0):
        u, v, z = _camera_pixels(points, cam_T_ego[i], torch.from_numpy(K[i]), (h, w), wh[i], float(near))
        scatter_min_depth(pooled[i], u, v, z, int(stride))
    return to_target(pooled)


def _camera_pixels(
    points: torch.Tensor,
    cam_T_ego: torch.Tensor,
    K: torch.Tensor,
    size: tuple[int, int],
    content: np.ndarray,
    near: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(column, row, depth)`` (M,) of the ego-frame ``points`` (P, 3) that one camera (``cam_T_ego``
    (4, 4), ``K`` (3, 3), images of ``size``) sees in front of ``near`` inside its ``content`` (w, h)."""
    cam = transform_points(cam_T_ego[None], points[None])[0]  # (P, 3)
    cam = cam[cam[:, 2] > near]  # the rest is behind the camera: not projected
    uv, z, valid = project_camera_points(cam[None], K[None], size, near)
    ij = torch.floor(uv[0] + 0.5).numpy().astype(np.int64)  # pixel column, row (the pixel-centre rule)
    ok = valid[0].numpy() & (ij[:, 0] < content[0]) & (ij[:, 1] < content[1])
    return ij[ok, 0], ij[ok, 1], z[0].numpy()[ok]


def record_depth(
    root: Path, fmt: str, record: Mapping, Ks: np.ndarray, image_size: Sequence[int], pad: bool
) -> np.ndarray:
    """The depth targets (N, ceil(H / 8), ceil(W / 8)) float16 of an index record (its ``lidar`` file and
    ``ego_T_lidar``, its cameras' ``ego_T_cam`` and sizes) for the images the data set returns: camera
    matrices ``Ks`` (N, 3, 3) of ``image_size``, fitted and padded with ``pad`` (else stretched).

    Raises:
        ValueError: the record has no LiDAR file, or the file cannot be read (named).
    """
    lidar = record.get("lidar")
    if not lidar:
        raise ValueError(f"LiDAR: sample {record.get('token')} has no LiDAR file in the index")
    pts = read_lidar_points(Path(root) / lidar["file"], fmt, np.asarray(lidar["ego_T_lidar"]))
    cams = record["cameras"]
    content = [image_scales(c["width"], c["height"], tuple(image_size), pad)[:2] for c in cams]
    ego_T_cam = np.asarray([c["ego_T_cam"] for c in cams], dtype=np.float64)
    return lidar_depth(pts, ego_T_cam, np.asarray(Ks, dtype=np.float64), image_size, np.asarray(content))
