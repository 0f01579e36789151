"""3D occluders (vehicles, poles, facades) as flat-shaded quads, drawn into camera images.

Faces are ego-frame quads (F, 4, 3). For one camera they are back-face culled (except two-sided walls),
near-plane clipped in the camera frame (Sutherland-Hodgman against ``z >= near``), projected with the pinhole
``K`` and filled with ``cv2.fillConvexPoly`` in painter's order (far objects first; facades, which stand
behind the sidewalks, before everything else). Faces of one convex prism never overlap after culling.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from safemap_geo.data.synthroad.props import Prism, Wall
from safemap_geo.data.synthroad.scene import Scene

__all__ = ["FaceSet", "scene_faces", "draw_faces", "face_polygons", "clip_near"]

_SHIFT = 4


@dataclass(frozen=True, eq=False)
class FaceSet:
    """Quads of a scene: ``faces`` (F, 4, 3) ego metres, ``normals`` (F, 3), ``colours`` (F, 3) float shaded
    RGB, ``obj`` (F,) object index, ``centres`` (O, 3) object centres, ``layer`` (O,) 0 = facade, 1 = other,
    ``two_sided`` (F,) bool."""

    faces: np.ndarray
    normals: np.ndarray
    colours: np.ndarray
    obj: np.ndarray
    centres: np.ndarray
    layer: np.ndarray
    two_sided: np.ndarray

    def __len__(self) -> int:
        return int(self.faces.shape[0])


def _prism_faces(prisms: list[Prism]) -> tuple[np.ndarray, np.ndarray]:
    """Side and top quads (M, 5, 4, 3) and outward normals (M, 5, 3) of M prisms with 4-point footprints."""
    fp = np.stack([np.asarray(p.footprint, dtype=np.float64) for p in prisms])  # (M, 4, 2)
    e1, e2 = fp[:, 1] - fp[:, 0], fp[:, 2] - fp[:, 1]
    cw = (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]) < 0
    fp[cw] = fp[cw][:, ::-1]  # counter-clockwise footprints
    z0 = np.array([p.z0 for p in prisms])[:, None]
    z1 = np.array([p.z1 for p in prisms])[:, None]
    a, b = fp, np.roll(fp, -1, axis=1)  # (M, 4, 2) edge starts and ends
    m = fp.shape[0]
    za, zb = np.broadcast_to(z0, (m, 4)), np.broadcast_to(z1, (m, 4))
    sides = np.stack(
        [
            np.concatenate([a, za[..., None]], -1),
            np.concatenate([b, za[..., None]], -1),
            np.concatenate([b, zb[..., None]], -1),
            np.concatenate([a, zb[..., None]], -1),
        ],
        axis=2,
    )  # (M, 4, 4, 3)
    top = np.concatenate([fp, zb[..., None]], -1)[:, None]  # (M, 1, 4, 3)
    e = b - a
    n_side = np.concatenate([e[..., 1:2], -e[..., 0:1], np.zeros((m, 4, 1))], -1)
    n_side /= np.linalg.norm(n_side, axis=-1, keepdims=True) + 1e-12
    n_top = np.broadcast_to(np.array([0.0, 0.0, 1.0]), (m, 1, 3))
    return np.concatenate([sides, top], 1), np.concatenate([n_side, n_top], 1)


def _wall_faces(w: Wall) -> tuple[np.ndarray, np.ndarray, list]:
    """Quads (S * (P - 1), 4, 3), normals and colours of a wall and its window bands (wall first)."""
    pts = np.asarray(w.pts, dtype=np.float64)
    a, b = pts[:-1], pts[1:]
    spans = [(0.0, w.height, w.colour)] + [(z0, z1, w.window_colour) for z0, z1 in w.bands]
    z = np.array([[z0, z1] for z0, z1, _ in spans])  # (S, 2)
    k = len(a)
    lo = np.repeat(z[:, 0], k)[:, None]
    hi = np.repeat(z[:, 1], k)[:, None]
    aa, bb = np.tile(a, (len(spans), 1)), np.tile(b, (len(spans), 1))
    faces = np.stack(
        [np.hstack([aa, lo]), np.hstack([bb, lo]), np.hstack([bb, hi]), np.hstack([aa, hi])], axis=1
    )
    e = b - a
    n = np.hstack([e[:, 1:2], -e[:, 0:1], np.zeros((k, 1))]) / (
        np.linalg.norm(e, axis=1, keepdims=True) + 1e-12
    )
    colours = [c for _, _, c in spans for _ in range(k)]
    return faces, np.tile(n, (len(spans), 1)), colours


def scene_faces(scene: Scene, sun_azimuth: float = 0.8, sun_elevation: float = 0.8) -> FaceSet:
    """All occluder quads of a scene with Lambert shading under a sun direction (radians)."""
    sun = np.array(
        [
            np.cos(sun_elevation) * np.cos(sun_azimuth),
            np.cos(sun_elevation) * np.sin(sun_azimuth),
            np.sin(sun_elevation),
        ]
    )
    faces, normals, colours, obj, two, centres, layer = [], [], [], [], [], [], []
    for k, w in enumerate(scene.facades):
        f, n, c = _wall_faces(w)
        faces.append(f)
        normals.append(n)
        colours += c
        obj.append(np.full(len(f), k))
        two.append(np.ones(len(f), bool))
        centres.append(np.array([*np.asarray(w.pts).mean(axis=0), 0.5 * w.height]))
        layer.append(0)
    prisms = list(scene.vehicles) + list(scene.poles)
    if prisms:
        f, n = _prism_faces(prisms)  # (M, 5, 4, 3)
        m = len(prisms)
        base = len(scene.facades)
        faces.append(f.reshape(-1, 4, 3))
        normals.append(n.reshape(-1, 3))
        colours += [p.colour for p in prisms for _ in range(5)]
        obj.append(np.repeat(np.arange(base, base + m), 5))
        two.append(np.zeros(5 * m, bool))
        centres += [np.array([*np.asarray(p.footprint).mean(axis=0), 0.5 * (p.z0 + p.z1)]) for p in prisms]
        layer += [1] * m
    if not faces:
        z = np.zeros((0, 3))
        return FaceSet(np.zeros((0, 4, 3)), z, z, np.zeros(0, int), z, np.zeros(0, int), np.zeros(0, bool))
    normals_a = np.concatenate(normals)
    two_a = np.concatenate(two)
    lambert = np.where(two_a, np.abs(normals_a @ sun), np.clip(normals_a @ sun, 0.0, None))
    shade = 0.55 + 0.45 * lambert
    return FaceSet(
        faces=np.concatenate(faces),
        normals=normals_a,
        colours=np.asarray(colours, dtype=np.float64) * shade[:, None],
        obj=np.concatenate(obj),
        centres=np.stack(centres),
        layer=np.asarray(layer),
        two_sided=two_a,
    )


def clip_near(poly: np.ndarray, near: float) -> np.ndarray:
    """Clip a convex polygon (V, 3) in camera coordinates to the half space ``z >= near``; (V', 3), maybe
    empty."""
    out = []
    n = len(poly)
    for i in range(n):
        a, b = poly[i], poly[(i + 1) % n]
        ina, inb = a[2] >= near, b[2] >= near
        if ina:
            out.append(a)
        if ina != inb:
            t = (near - a[2]) / (b[2] - a[2])
            out.append(a + t * (b - a))
    return np.asarray(out) if out else np.zeros((0, 3))


def draw_faces(
    image: np.ndarray,
    faceset: FaceSet,
    K: np.ndarray,
    cam_T_ego: np.ndarray,
    haze_colour: tuple[float, float, float] = (200.0, 200.0, 200.0),
    haze_density: float = 0.0,
    near: float = 0.1,
    ids: np.ndarray | None = None,
) -> np.ndarray:
    """Draw a scene's faces into one camera image in place (and return it).

    Args:
        image: (H, W, 3) uint8, modified in place.
        faceset: from :func:`scene_faces`.
        K: camera matrix (3, 3). cam_T_ego: (4, 4).
        haze_colour, haze_density: distance haze ``a = 1 - exp(-d * density)`` towards ``haze_colour``.
        near: near-plane depth (m).
        ids: optional (H, W) int32 face-index buffer, filled in the same painter's order (face ``f`` writes
            ``f + 1``, without anti-aliasing), so each pixel ends with the face the image shows there.
    """
    h, w = image.shape[:2]
    if ids is not None and (ids.shape != (h, w) or ids.dtype != np.int32):
        raise ValueError(f"draw_faces: ids must be an ({h}, {w}) int32 array, got {ids.shape} {ids.dtype}")
    polys = face_polygons(faceset, K, cam_T_ego, (h, w), near)
    if not polys:
        return image
    R, t = cam_T_ego[:3, :3], cam_T_ego[:3, 3]
    dist_obj = np.linalg.norm(faceset.centres - (-R.T @ t)[None], axis=1)
    haze = 1.0 - np.exp(-dist_obj * haze_density)
    hc = np.asarray(haze_colour, dtype=np.float64)
    cols = faceset.colours * (1 - haze[faceset.obj])[:, None] + hc[None] * haze[faceset.obj][:, None]
    col_list = cols.tolist()
    for f, ipts in polys:
        cv2.fillConvexPoly(image, ipts, col_list[f], cv2.LINE_AA, _SHIFT)
        if ids is not None:
            cv2.fillConvexPoly(ids, ipts, f + 1, cv2.LINE_8, _SHIFT)
    return image


def face_polygons(
    faceset: FaceSet, K: np.ndarray, cam_T_ego: np.ndarray, image_size: tuple[int, int], near: float = 0.1
) -> list[tuple[int, np.ndarray]]:
    """The faces one camera shows, in painter's order: ``[(face index, pixel polygon (V, 2) int32 with
    _SHIFT fractional bits)]`` after back-face culling, near-plane clipping and off-image culling."""
    if len(faceset) == 0:
        return []
    h, w = image_size
    R, t = cam_T_ego[:3, :3], cam_T_ego[:3, 3]
    centre = -R.T @ t
    faces = faceset.faces
    fc = faces.mean(axis=1)
    front = faceset.two_sided | (np.einsum("fk,fk->f", faceset.normals, centre[None] - fc) > 0)
    pc = faces @ R.T + t  # (F, 4, 3)
    z = pc[..., 2]
    keep = front & (z >= near).any(axis=1)
    allfront = (z >= near).all(axis=1)
    zs = np.where(allfront[:, None], z, 1.0)
    uv = np.einsum("ij,fkj->fki", K[:2, :3], pc / zs[..., None])
    off = (
        (uv[..., 0].max(1) < -1)
        | (uv[..., 0].min(1) > w)
        | (uv[..., 1].max(1) < -1)
        | (uv[..., 1].min(1) > h)
    ) & allfront
    keep &= ~off
    idx = np.flatnonzero(keep)
    if idx.size == 0:
        return []
    dist_obj = np.linalg.norm(faceset.centres - centre[None], axis=1)
    key = dist_obj + 1e4 * (faceset.layer == 0)
    order = idx[np.argsort(-key[faceset.obj[idx]], kind="stable")]
    scale = float(1 << _SHIFT)
    ipts_all = np.round(np.clip(uv, -(2**22), 2**22) * scale).astype(np.int32)  # (F, 4, 2) fixed point
    out = []
    for f in order.tolist():
        if allfront[f]:
            out.append((f, ipts_all[f]))
            continue
        poly = clip_near(pc[f], near)
        if len(poly) < 3:
            continue
        pts = (K[:2, :3] @ (poly / poly[:, 2:3]).T).T
        out.append((f, np.round(np.clip(pts, -(2**22), 2**22) * scale).astype(np.int32)))
    return out
