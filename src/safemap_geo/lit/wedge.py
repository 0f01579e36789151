"""Where the gain comes from: Chamfer AP split by where a map element lies relative to a missing camera.

For a condition with one missing camera ``m`` (``missing:<CAM>`` / ``persistent:<CAM>``), every GT instance
and every prediction goes to one group by its points (ground plane, z = 0; occluders ignored):

- ``outside``: less than ``min_inside`` (default 0.3) of its points (20, by arc length) lie in ``m``'s ground
  wedge (the ground ``m`` would see); a long divider that runs through several wedges counts as inside each of
  them once a third of it lies there;
- ``mostly-covered``: inside the wedge, and more than half of its in-wedge points seen by another camera now
  or, for sequences, by a camera available in the previous key frame the model reads (``prev_T_ego``: t-1,
  or the model's ``temporal_frame``; under ``persistent:`` ``m`` is not available then, under ``missing:``
  it is);
- ``mostly-unseen``: inside the wedge, and at most half of its in-wedge points seen by an available camera
  now or then (so up to half of them may be seen).

Each group is scored as its own data set (its GT against the predictions assigned to the same group), like a
distance-range AP in detection: so a prediction in the wrong region is a false positive of its own group.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch

from safemap_geo.eval.conditions import parse_condition
from safemap_geo.geometry.projection import project_points
from safemap_geo.geometry.rig import CameraRig
from safemap_geo.lit import metrics

__all__ = ["GROUPS", "point_visibility", "split_by_wedge", "wedge_groups", "wedge_scores"]

GROUPS = ("mostly-covered", "mostly-unseen", "outside")


def point_visibility(xy: np.ndarray, rig: CameraRig, prev_T_ego: np.ndarray | None = None) -> np.ndarray:
    """Which cameras see ground points ``xy`` (P, 2) (ego metres): (P, N) bool now, or (2, P, N) with a
    previous
    frame (``prev_T_ego`` (4, 4): current ego -> previous ego), the previous frame's visibility second."""
    pts = torch.as_tensor(np.asarray(xy, dtype=np.float64)).reshape(-1, 2)
    ground = torch.cat([pts, torch.zeros(len(pts), 1, dtype=pts.dtype)], 1)
    r = rig.to(dtype=torch.float64)
    now = project_points(ground, r).valid.T.numpy()
    if prev_T_ego is None:
        return now
    T = torch.as_tensor(np.asarray(prev_T_ego, dtype=np.float64))
    prev = ground @ T[:3, :3].T + T[:3, 3]
    return np.stack([now, project_points(prev, r).valid.T.numpy()])


def _resample(pts: np.ndarray, num: int = 20) -> np.ndarray:
    pts = np.asarray(pts, dtype=np.float64).reshape(-1, 2)
    if len(pts) < 2:
        return pts
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 0:
        return pts[:1]
    t = np.linspace(0.0, s[-1], num)
    return np.stack([np.interp(t, s, pts[:, 0]), np.interp(t, s, pts[:, 1])], 1)


def wedge_groups(
    instances: Sequence[np.ndarray],
    rig: CameraRig,
    missing: int,
    prev_T_ego: np.ndarray | None = None,
    prev_available: Sequence[bool] | None = None,
    min_inside: float = 0.3,
) -> list[str]:
    """The group (:data:`GROUPS`) of each instance (P_k, 2) for missing camera index ``missing``.

    Args:
        instances: polylines in metres (resampled to 20 points by arc length here).
        rig: the N cameras.
        missing: index of the missing camera.
        prev_T_ego: (4, 4) current ego -> previous ego, for sequences; None: the current frame only.
        prev_available: (N,) cameras available in the previous frame (default: all but ``missing``).
        min_inside: share of an instance's points in the wedge from which it counts as inside.
    """
    n = len(rig)
    if not 0 <= int(missing) < n:
        raise ValueError(f"wedge_groups: missing camera index {missing} outside a rig of {n} cameras")
    others = np.ones(n, dtype=bool)
    others[missing] = False
    prev_avail = others if prev_available is None else np.asarray(prev_available, dtype=bool)
    if len(instances) == 0:
        return []
    resampled = [_resample(inst) for inst in instances]
    sizes = [len(p) for p in resampled]
    vis = point_visibility(np.concatenate(resampled), rig, prev_T_ego)  # one projection for every instance
    now = vis if prev_T_ego is None else vis[0]
    seen = now[:, others].any(1)
    if prev_T_ego is not None:
        seen = seen | vis[1][:, prev_avail].any(1)
    out = []
    for k0, k1 in zip(np.cumsum([0, *sizes[:-1]]), np.cumsum(sizes)):
        inside = now[k0:k1, missing]
        if inside.mean() < min_inside:
            out.append("outside")
        else:
            out.append("mostly-covered" if seen[k0:k1][inside].mean() > 0.5 else "mostly-unseen")
    return out


def split_by_wedge(
    predictions: Sequence[Mapping[str, Any]],
    ground_truths: Sequence[Mapping[str, Any]],
    rig: CameraRig,
    missing: int,
    prev_T_ego: Sequence[np.ndarray | None] | None = None,
    persistent: bool = False,
) -> dict[str, tuple[list[dict], list[dict]]]:
    """Per group, ``(predictions, ground truths)`` of every sample restricted to the group's instances.

    ``prev_T_ego``: per sample, (4, 4) or None; ``persistent``: the missing camera is missing in the previous
    frame too (else it is available then).
    """
    n = len(rig)
    prev_avail = np.ones(n, dtype=bool)
    if persistent:
        prev_avail[missing] = False
    out: dict[str, tuple[list[dict], list[dict]]] = {g: ([], []) for g in GROUPS}
    for i, (pred, gt) in enumerate(zip(predictions, ground_truths)):
        pose = None if prev_T_ego is None else prev_T_ego[i]
        g_gt = wedge_groups(gt["pts"], rig, missing, pose, prev_avail)
        g_pr = wedge_groups(list(pred["pts"]), rig, missing, pose, prev_avail)
        for group in GROUPS:
            gi = [k for k, g in enumerate(g_gt) if g == group]
            pi = [k for k, g in enumerate(g_pr) if g == group]
            out[group][1].append({"pts": [gt["pts"][k] for k in gi], "labels": np.asarray(gt["labels"])[gi]})
            out[group][0].append(
                {
                    "pts": np.asarray(pred["pts"])[pi],
                    "labels": np.asarray(pred["labels"])[pi],
                    "scores": np.asarray(pred["scores"])[pi],
                }
            )
    return out


def wedge_scores(
    result: Any, rig: CameraRig, class_names: Sequence[str] = metrics.CLASS_NAMES
) -> list[dict[str, Any]]:
    """Rows ``{condition, group, mAP, AP, num_gt}`` for every one-missing-camera condition of a benchmark
    result (``mAP`` None for a group without GT instances).

    Args:
        result: a :class:`~safemap_geo.lit.benchmark.BenchmarkResult` (``prev_T_ego`` per sample for
            sequences).
        rig: the cameras.
    """
    rows = []
    poses = getattr(result, "prev_T_ego", None) or None
    for cond, preds in result.predictions.items():
        c = parse_condition(cond)
        if c.kind not in ("missing", "persistent"):
            continue
        cam = rig.index(c.camera)
        split = split_by_wedge(preds, result.ground_truths, rig, cam, poses, persistent=c.persistent)
        for group, (p, g) in split.items():
            num = int(sum(len(x["pts"]) for x in g))
            s = metrics.score(p, g, class_names) if num else {"mAP": None, "AP": {}}  # no GT in the group
            rows.append({"condition": cond, "group": group, "mAP": s["mAP"], "AP": s["AP"], "num_gt": num})
    return rows
