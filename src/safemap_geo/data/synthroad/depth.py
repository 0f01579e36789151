"""Depth targets of SynthRoad cameras: occluder faces' depth from their plane equations, pooled to a
supervision stride by BEVDepth's rule (the minimum valid depth in each ``stride x stride`` patch;
:mod:`safemap_geo.data.depth_targets`).

Depths are camera-frame z (along the optical axis, metres). Pixels use the renderer's convention: pixel
``(u, v)`` has its centre at integer coordinates. The ground's pooled depth is static per rig (computed
once, exactly); a scene's faces lower it where they show: every face is nearer than the ground it hides, so
the minimum over a patch's ground pixels (hidden ones included) and its face pixels is the minimum over what
the patch shows. Face depths are read on a lattice of every ``step``-th pixel (:func:`face_sample_step`).
"""

from __future__ import annotations

import numpy as np

from safemap_geo.data.depth_targets import scatter_min_depth
from safemap_geo.data.synthroad.occluders import FaceSet

__all__ = ["face_inverse_depth", "face_sample_step", "pool_face_depth"]


def face_sample_step(stride: int) -> int:
    """Pixel step of the face-depth lattice for a pooling stride: 4 x 4 samples per patch from stride 8."""
    return max(1, int(stride) // 4)


def face_inverse_depth(faceset: FaceSet, K: np.ndarray, cam_T_ego: np.ndarray) -> np.ndarray:
    """Per face, the affine map (F, 3) from a pixel ``(u, v, 1)`` to the inverse camera depth ``1 / z`` of
    the face's plane along that pixel's ray.

    With the plane ``n . X = c`` in the camera frame and the ray ``X = z K^-1 (u, v, 1)`` (camera z of
    ``K^-1 (u, v, 1)`` is 1), ``1 / z = (n^T K^-1 / c) (u, v, 1)``. A plane through the camera centre (seen
    edge-on) gives a row of zeros.
    """
    R, t = cam_T_ego[:3, :3], cam_T_ego[:3, 3]
    n = faceset.normals @ R.T  # (F, 3) camera-frame normals
    c = np.einsum("fk,fk->f", n, faceset.faces[:, 0] @ R.T + t)
    coef = n @ np.linalg.inv(K)  # rows n^T K^-1
    safe = np.abs(c) > 1e-9
    return np.where(safe[:, None], coef / np.where(safe, c, 1.0)[:, None], 0.0)


def pool_face_depth(
    pooled: np.ndarray,
    ids: np.ndarray,
    faceset: FaceSet,
    K: np.ndarray,
    cam_T_ego: np.ndarray,
    stride: int,
    step: int = 1,
) -> np.ndarray:
    """Lower ``pooled`` (ceil(H / s), ceil(W / s)) float32 in place (and return it) to the depth of the
    faces in ``ids`` (H, W) int (face index + 1; 0: no face) read at every ``step``-th pixel; an edge-on
    face is skipped."""
    hd, wd = -(-ids.shape[0] // stride), -(-ids.shape[1] // stride)
    if pooled.shape != (hd, wd):
        raise ValueError(
            f"pool_face_depth: pooled must be {(hd, wd)} for ids {ids.shape}, got {pooled.shape}"
        )
    sub = ids[::step, ::step]
    hit = np.flatnonzero(sub)
    if hit.size == 0:
        return pooled
    coef = face_inverse_depth(faceset, K, cam_T_ego)[sub.ravel()[hit] - 1]  # (P, 3)
    u, v = (hit % sub.shape[1]) * step, (hit // sub.shape[1]) * step
    inv = coef[:, 0] * u + coef[:, 1] * v + coef[:, 2]
    ok = inv > 1e-6
    return scatter_min_depth(pooled, u[ok], v[ok], 1.0 / inv[ok], stride)
