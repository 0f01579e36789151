"""Perspective-view segmentation targets: the GT map polylines drawn into every camera's feature map.

MapTRv2's auxiliary PV segmentation supervises the image features with the map elements as the cameras see
them. Each GT polyline (ego metres on the ground, z = 0) is cut into short segments (densified), moved into
every camera (OpenCV frame), clipped at a near plane (a segment crossing behind the camera keeps its part in
front; one wholly behind draws nothing, never a line projected through the camera centre), projected with
the camera matrix scaled to the feature map (:func:`~safemap_geo.geometry.scale_intrinsics`, pixel centres
kept), clipped to the feature map (:func:`clip_segments_box`) and drawn per class with ``cv2.polylines`` at a
fixed width in feature pixels.

The projection is kornia's (:func:`~safemap_geo.geometry.project_camera_points`); a straight segment in
front of a pinhole camera projects to a straight segment, so the clipping is exact per segment; the
densification keeps the raster near the projected line (cv2 rounds each segment's ends to whole pixels).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import cv2
import numpy as np
import torch
from kornia.geometry.linalg import transform_points

from safemap_geo.geometry import check_image_size, project_camera_points, scale_intrinsics

__all__ = ["build_pv_targets", "clip_segments_box", "clip_segments_near", "densify_segments", "pv_line_masks"]

_SHIFT = 4  # fractional bits of the cv2 drawing coordinates


def densify_segments(
    polylines: Sequence[np.ndarray], step: float | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The edges of polylines (P_k, 2) cut into segments no longer than ``step`` (None: the edges).

    Each edge is split into ``ceil(length / step)`` equal parts (a zero-length edge stays one segment), so the
    segments of a polyline run through all its vertices, end to end.

    Returns:
        ``(start (S, 2), end (S, 2), owner (S,) int64)``: the segments' end points in float64 and the index of
        the polyline each belongs to.
    """
    if step is not None and not step > 0:
        raise ValueError(f"densify_segments: step must be > 0 or None, got {step}")
    arrs = [np.asarray(p, dtype=np.float64) for p in polylines]
    for k, arr in enumerate(arrs):
        if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] < 2:
            raise ValueError(
                f"densify_segments: polyline {k} must have shape (P, 2) with P >= 2, got {arr.shape}"
            )
    if not arrs:
        return np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0, dtype=np.int64)
    a = np.concatenate([arr[:-1] for arr in arrs])
    d = np.concatenate([arr[1:] for arr in arrs]) - a
    if not (np.isfinite(a).all() and np.isfinite(d).all()):
        raise ValueError("densify_segments: a polyline contains NaN or inf")
    owner = np.repeat(np.arange(len(arrs)), [len(arr) - 1 for arr in arrs])
    length = np.linalg.norm(d, axis=1)
    parts = np.ones(len(a), dtype=np.int64) if step is None else np.maximum(np.ceil(length / step), 1)
    parts = parts.astype(np.int64)
    edge = np.repeat(np.arange(len(a)), parts)
    j = np.arange(len(edge)) - np.repeat(np.cumsum(parts) - parts, parts)  # the part's index in its edge
    f0, f1 = (j / parts[edge])[:, None], ((j + 1) / parts[edge])[:, None]
    return a[edge] + f0 * d[edge], a[edge] + f1 * d[edge], owner[edge]


def clip_segments_near(
    start: torch.Tensor, end: torch.Tensor, near: float = 0.1
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Clip camera-frame segments to the half space ``z >= near`` (in front of the camera).

    Args:
        start, end: the segments' end points (..., 3), OpenCV camera frame (z forward).
        near: the near plane's depth in metres (> 0).

    Returns:
        ``(start, end, keep)``: the clipped end points (..., 3) (an end behind the plane moved onto it along
        the segment) and ``keep`` (...,) bool, False for a segment wholly behind the plane (its points are
        then unchanged and meaningless).
    """
    if start.shape != end.shape or start.shape[-1] != 3:
        raise ValueError(
            f"clip_segments_near: start and end must both be (..., 3), got {tuple(start.shape)} and "
            f"{tuple(end.shape)}"
        )
    if not near > 0:
        raise ValueError(f"clip_segments_near: near must be > 0, got {near}")
    za, zb = start[..., 2], end[..., 2]
    keep = (za >= near) | (zb >= near)
    dz = zb - za
    t = ((near - za) / torch.where(dz == 0, torch.ones_like(dz), dz)).clamp(0.0, 1.0)[..., None]
    cut = start + t * (end - start)  # the point of the segment on the plane (when it crosses it)
    new_start = torch.where((za < near)[..., None] & keep[..., None], cut, start)
    new_end = torch.where((zb < near)[..., None] & keep[..., None], cut, end)
    return new_start, new_end, keep


def _check_cameras(intrinsics: torch.Tensor, ego_T_cam: torch.Tensor) -> None:
    for name, t, shape in (("intrinsics", intrinsics, (3, 3)), ("ego_T_cam", ego_T_cam, (4, 4))):
        if not isinstance(t, torch.Tensor) or t.ndim != 3 or tuple(t.shape[1:]) != shape:
            got = tuple(t.shape) if isinstance(t, torch.Tensor) else type(t).__name__
            raise ValueError(f"pv_line_masks: {name} must be a tensor (N, {shape[0]}, {shape[1]}), got {got}")
        if not bool(torch.isfinite(t).all()):
            raise ValueError(f"pv_line_masks: {name} contains NaN or inf")
    if intrinsics.shape[0] != ego_T_cam.shape[0]:
        raise ValueError(
            f"pv_line_masks: {intrinsics.shape[0]} intrinsics but {ego_T_cam.shape[0]} ego_T_cam matrices"
        )


def _feature_size(feature_size: Sequence[int]) -> tuple[int, int]:
    try:
        h, w = (int(v) for v in feature_size)
    except (TypeError, ValueError):
        raise ValueError(f"pv_line_masks: feature_size must be (h, w), got {feature_size!r}") from None
    if h < 1 or w < 1:
        raise ValueError(f"pv_line_masks: feature_size must be positive, got {(h, w)}")
    return h, w


def _ground(xy: np.ndarray) -> np.ndarray:
    """Ground points (M, 3) (z = 0) of ego (x, y) points (M, 2)."""
    return np.concatenate([xy, np.zeros((len(xy), 1))], axis=1)


def _labels(labels: Sequence[int], count: int, num_classes: int) -> np.ndarray:
    out = np.asarray(labels, dtype=np.int64).reshape(-1)
    if len(out) != count:
        raise ValueError(f"pv_line_masks: {count} polylines but {len(out)} labels")
    bad = out[(out < 0) | (out >= num_classes)]
    if len(bad):
        raise ValueError(f"pv_line_masks: label {int(bad[0])} outside [0, {num_classes})")
    return out


def clip_segments_box(
    seg: np.ndarray, low: tuple[float, float], high: tuple[float, float]
) -> tuple[np.ndarray, np.ndarray]:
    """Clip 2D segments (..., 2 ends, 2) to the box ``low <= (x, y) <= high`` (Liang-Barsky, in float).

    A segment's end behind the near plane projects far off the image; clipping keeps cv2's fixed-point
    coordinates small and skips the segments that miss the feature map.

    Returns:
        ``(clipped (..., 2, 2), keep (...,) bool)``: False for a segment that misses the box.
    """
    start, d = seg[..., 0, :], seg[..., 1, :] - seg[..., 0, :]
    lo, hi = np.asarray(low, dtype=np.float64), np.asarray(high, dtype=np.float64)
    p = np.concatenate([-d, d], axis=-1)  # (..., 4): x >= lo, y >= lo, x <= hi, y <= hi
    q = np.concatenate([start - lo, hi - start], axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = q / p
    t0 = np.where(p < 0, r, 0.0).max(axis=-1, initial=0.0)
    t1 = np.where(p > 0, r, 1.0).min(axis=-1, initial=1.0)
    keep = (t0 <= t1) & ~((p == 0) & (q < 0)).any(axis=-1)
    clipped = np.stack([start + t0[..., None] * d, start + t1[..., None] * d], axis=-2)
    return clipped, keep


def pv_line_masks(
    polylines: Sequence[np.ndarray],
    labels: Sequence[int],
    intrinsics: torch.Tensor,
    ego_T_cam: torch.Tensor,
    image_size: Sequence[int],
    feature_size: Sequence[int],
    num_classes: int = 3,
    thickness: int = 1,
    near: float = 0.1,
    step: float | None = 1.0,
) -> np.ndarray:
    """Per-camera, per-class masks (N, C, h, w) float32 of one sample's GT polylines (1 on the lines).

    Args:
        polylines: K polylines (P_k, 2), ego (x, y) metres on the ground (z = 0).
        labels: K class indices in [0, num_classes).
        intrinsics: (N, 3, 3) camera matrices for images of ``image_size``.
        ego_T_cam: (N, 4, 4) camera -> ego poses (OpenCV cameras).
        image_size: ``(H, W)`` of the images the intrinsics belong to.
        feature_size: ``(h, w)`` of the masks (the PV features: the image size over the PV stride).
        num_classes: C.
        thickness: line width in feature pixels (>= 1).
        near: near-plane depth in metres: the parts of segments closer than it are cut off.
        step: densification step in metres (None: the polylines' own edges). cv2 draws a segment between
            its ends rounded to whole pixels, so a long shallow segment moves by up to half a pixel over its
            slope; short segments keep that error local (at the price of a 4-connected staircase where they
            are shorter than a pixel).
    """
    _check_cameras(intrinsics, ego_T_cam)
    (big_h, big_w), (h, w) = check_image_size(image_size), _feature_size(feature_size)
    if isinstance(thickness, bool) or int(thickness) != thickness or int(thickness) < 1:
        raise ValueError(f"pv_line_masks: thickness must be an integer >= 1, got {thickness!r}")
    labels = _labels(labels, len(polylines), num_classes)
    n = intrinsics.shape[0]
    out = np.zeros((n, num_classes, h, w), dtype=np.uint8)
    start, end, owner = densify_segments(polylines, step)
    cls, s = labels[owner], len(owner)
    if not s:
        return out.astype(np.float32)
    K = scale_intrinsics(intrinsics.double(), w / big_w, h / big_h)
    pts = torch.from_numpy(_ground(np.concatenate([start, end])))[None].expand(n, -1, -1)
    cam = transform_points(torch.linalg.inv(ego_T_cam.double()), pts)  # (N, 2S, 3)
    a, b, keep = clip_segments_near(cam[:, :s], cam[:, s:], near)
    uv = project_camera_points(torch.cat([a, b], dim=1), K, (h, w), min_depth=near / 2).uv.numpy()
    margin = float(thickness)  # a thick line whose centre runs just off the image still touches it
    box, inside = clip_segments_box(
        np.stack([uv[:, :s], uv[:, s:]], axis=2), (-0.5 - margin,) * 2, (w - 0.5 + margin, h - 0.5 + margin)
    )  # (N, S, 2 ends, 2) pixels
    keep = keep.numpy() & inside
    xy = np.round(np.where(keep[..., None, None], box, 0.0) * (1 << _SHIFT)).astype(np.int32)
    for i, c in sorted(set(zip(*np.nonzero(keep)[:1], cls[np.nonzero(keep)[1]]))):
        layer = np.ascontiguousarray(out[i, c])
        sel = keep[i] & (cls == c)
        cv2.polylines(layer, list(xy[i, sel]), False, 1, int(thickness), cv2.LINE_8, _SHIFT)
        out[i, c] = layer
    return out.astype(np.float32)
    K = scale_intrinsics(intrinsics.double(), w / big_w, h / big_h)
    cam_T_ego = torch.linalg.inv(ego_T_cam.double())
    pts = torch.from_numpy(np.concatenate([start, end]))[None].expand(n, -1, -1)
    cam = transform_points(cam_T_ego, pts)  # (N, 2S, 3)
    a, b, keep = clip_segments_near(cam[:, : len(cls)], cam[:, len(cls) :], near)
    uv = project_camera_points(torch.cat([a, b], dim=1), K, (h, w), min_depth=near / 2).uv
    xy = np.round(uv.numpy() * (1 << _SHIFT)).astype(np.int64)
    xy = np.stack([xy[:, : len(cls)], xy[:, len(cls) :]], axis=2)  # (N, S, 2 ends, 2)
    limit = np.iinfo(np.int32).max // 2  # what cv2 takes; only a far off-image end point comes near it
    keep_np = keep.numpy() & (np.abs(xy) < limit).all(axis=(2, 3))
    for i in range(n):
        for c in np.unique(cls[keep_np[i]]):
            sel = keep_np[i] & (cls == c)
            layer = np.ascontiguousarray(out[i, c])
            cv2.polylines(
                layer, list(xy[i, sel].astype(np.int32)), False, 1, int(thickness), cv2.LINE_8, _SHIFT
            )
            out[i, c] = layer
    return out.astype(np.float32)


def build_pv_targets(
    gt_pts: Sequence[Sequence[np.ndarray]],
    gt_labels: Sequence[torch.Tensor],
    intrinsics: torch.Tensor,
    ego_T_cam: torch.Tensor,
    image_size: Sequence[int],
    feature_size: Sequence[int],
    device: torch.device | str | None = None,
    **options: Any,
) -> torch.Tensor:
    """The batch's PV segmentation targets (B, N, C, h, w) float32 (:func:`pv_line_masks` per sample).

    Args:
        gt_pts: B lists of metric polylines (P_k, 2), as ``collate_samples`` gives.
        gt_labels: B label tensors (K_b,).
        intrinsics: (B, N, 3, 3). ego_T_cam: (B, N, 4, 4). image_size: ``(H, W)``. feature_size: ``(h, w)``.
        device: device of the result (default CPU).
        options: ``num_classes``, ``thickness``, ``near``, ``step`` of :func:`pv_line_masks`.
    """
    if not isinstance(intrinsics, torch.Tensor) or intrinsics.ndim != 4:
        raise ValueError("build_pv_targets: intrinsics must be a (B, N, 3, 3) tensor")
    if not isinstance(ego_T_cam, torch.Tensor) or ego_T_cam.ndim != 4:
        raise ValueError("build_pv_targets: ego_T_cam must be a (B, N, 4, 4) tensor")
    if not len(gt_pts) == len(gt_labels) == intrinsics.shape[0] == ego_T_cam.shape[0]:
        raise ValueError(
            f"build_pv_targets: {len(gt_pts)} samples of gt_pts, {len(gt_labels)} of gt_labels, "
            f"{intrinsics.shape[0]} of intrinsics and {ego_T_cam.shape[0]} of ego_T_cam"
        )
    intrinsics, ego_T_cam = intrinsics.detach().cpu(), ego_T_cam.detach().cpu()
    masks = [
        pv_line_masks(
            polys,
            torch.as_tensor(labels).reshape(-1).tolist(),
            intrinsics[b],
            ego_T_cam[b],
            image_size,
            feature_size,
            **options,
        )
        for b, (polys, labels) in enumerate(zip(gt_pts, gt_labels))
    ]
    return torch.from_numpy(np.stack(masks)).to(device)
