"""SynthRoad sequences: the current key frame plus the previous ``T`` key frames of the same scene.

A scene is generated once in the current ego frame (:func:`~.scene.generate_scene`); the
ego drove along its lane to get there, at a speed drawn per item, so the previous key frames are the same
world seen from poses ``k * dt`` seconds back along the lane (same lateral offset and heading jitter with
respect to the lane). Each previous frame is the scene expressed in that pose's frame
(:func:`transform_scene`) and rendered by the same renderer.

Items are :class:`~safemap_geo.data.synthroad.dataset.SynthRoad` items (the current frame is bit-for-bit the
single-frame item of the same index) plus

- ``prev_images`` (T, N, 3, H, W) float32 in [0, 1]: frame ``t-1`` first, then ``t-2``, ...;
- ``prev_T_ego`` (T, 4, 4) float32: maps current-ego coordinates into each previous ego frame (``A_T_B``);
- ``meta["speed"]`` (m/s) and ``meta["dt"]`` (s);
- ``meta["gt_ids"]`` (K,) int64: an instance id per GT instance of the current frame, and
  ``meta["prev_gt"]``: per previous frame (t-1 first) ``{"pts", "labels", "ids"}``, that frame's GT in its own
  ego frame with the same ids for the same map elements (:func:`~.gt.link_instances`), so map elements can be
  followed through the sequence (C-mAP, :mod:`safemap_geo.eval.consistency`).

Everything is deterministic per ``(seed, split, index)``: the speed comes from a child stream of the scene
seed.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np
import shapely.affinity
import torch

from safemap_geo.data.map_gt import pose_matrix_2d as pose_matrix
from safemap_geo.data.synthroad.dataset import SynthRoad
from safemap_geo.data.synthroad.gt import extract_gt, link_instances
from safemap_geo.data.synthroad.roads import rigid_2d
from safemap_geo.data.synthroad.scene import Scene

__all__ = ["SynthRoadSequence", "lane_poses", "pose_matrix", "transform_scene"]

_SPEED_KEY = 0x5350  # child stream of the scene seed that draws the ego speed


def lane_poses(scene: Scene, distances: Sequence[float]) -> list[tuple[float, float, float]]:
    """Poses ``(x, y, yaw)`` in the current ego frame of the ego ``d`` metres back along its lane, per ``d``.

    The ego keeps the lateral offset and heading jitter it has at the current frame with respect to the main
    road's centre line (``scene.roads[0]``); a pose before the road's first sample extrapolates the first
    sample's heading.
    """
    road = scene.roads[0]
    i = int(np.argmin(np.linalg.norm(road.xy, axis=1)))
    c0, h0, _, _ = road.at(float(road.s[i]))
    n0 = np.array([-np.sin(h0), np.cos(h0)])
    t0 = np.array([np.cos(h0), np.sin(h0)])
    lateral = float(np.dot(-c0, n0))
    s0 = float(road.s[i]) + float(np.dot(-c0, t0))  # arc length of the ego's foot point on the centre line
    yaw_offset = -h0  # the ego's heading (0 in its own frame) relative to the road
    out = []
    for d in distances:
        s = s0 - float(d)
        c, h, _, _ = road.at(max(s, float(road.s[0])))
        if s < road.s[0]:
            c = c + (s - road.s[0]) * np.array([np.cos(h), np.sin(h)])
        p = c + lateral * np.array([-np.sin(h), np.cos(h)])
        out.append((float(p[0]), float(p[1]), float(h + yaw_offset)))
    return out


def _affine(geom, origin: np.ndarray, yaw: float):
    c, s = np.cos(yaw), np.sin(yaw)
    # q = R(-yaw) (p - o) as shapely's [a, b, d, e, xoff, yoff]
    return shapely.affinity.affine_transform(
        geom, [c, s, -s, c, -(c * origin[0] + s * origin[1]), s * origin[0] - c * origin[1]]
    )


def transform_scene(scene: Scene, pose: tuple[float, float, float], resolution: float = 0.1) -> Scene:
    """``scene`` expressed in the frame of ``pose = (x, y, yaw)`` (a pose in the scene's frame).

    Every ground and 3D element moves rigidly (``R(-yaw) (p - (x, y))``); the sun azimuth turns with the
    frame, and the ground texture offset follows the translation in raster pixels of ``resolution`` m (the
    texture is not rotated: the yaw between key frames is a few degrees).
    """
    o = np.array(pose[:2], dtype=np.float64)
    yaw = float(pose[2])

    def pts(a):
        return rigid_2d(np.asarray(a, dtype=np.float64), o, yaw)

    app = scene.appearance
    if app is not None:
        # raster rows run along -x and columns along -y: a world point moves by (x, y) / resolution pixels
        off = (
            int(app.texture_offset[0] - round(o[0] / resolution)),
            int(app.texture_offset[1] - round(o[1] / resolution)),
        )
        app = replace(
            app,
            patches=tuple(pts(p) for p in app.patches),
            sun_azimuth=app.sun_azimuth - yaw,
            texture_offset=off,
        )
    return replace(
        scene,
        roads=[r.transformed(o, yaw) for r in scene.roads],
        road_area=_affine(scene.road_area, o, yaw),
        dividers=[replace(d, pts=pts(d.pts)) for d in scene.dividers],
        crossings=[pts(c) for c in scene.crossings],
        stripes=[pts(s) for s in scene.stripes],
        vehicles=[replace(v, footprint=pts(v.footprint)) for v in scene.vehicles],
        poles=[replace(p, footprint=pts(p.footprint)) for p in scene.poles],
        facades=[replace(w, pts=pts(w.pts)) for w in scene.facades],
        appearance=app,
    )


class SynthRoadSequence(SynthRoad):
    """SynthRoad items with the previous ``frames`` key frames (module docstring).

    Args:
        split, size, seed, rig, image_size, cache_dir, **kwargs: as :class:`SynthRoad` (the cache holds the
            current frames only).
        frames: T >= 1 previous key frames.
        dt: seconds between key frames (> 0; nuScenes key frames: 0.5 s).
        speed: ``(min, max)`` ego speed in m/s, drawn uniformly per item (0 <= min <= max <= 30).
    """

    def __init__(
        self,
        split: str,
        size: int,
        seed: int = 0,
        rig=None,
        image_size=None,
        cache_dir=None,
        *,
        frames: int = 1,
        dt: float = 0.5,
        speed: Sequence[float] = (4.0, 14.0),
        **kwargs,
    ) -> None:
        super().__init__(split, size, seed, rig, image_size, cache_dir, **kwargs)
        if isinstance(frames, bool) or int(frames) != frames or int(frames) < 1:
            raise ValueError(f"sequence.frames must be an integer >= 1, got {frames!r}")
        if not (np.isfinite(float(dt)) and float(dt) > 0):
            raise ValueError(f"sequence.dt must be a positive number of seconds, got {dt!r}")
        try:
            lo, hi = (float(v) for v in speed)
        except (TypeError, ValueError):
            raise ValueError(f"sequence.speed must be (min, max) m/s, got {speed!r}") from None
        if not 0.0 <= lo <= hi <= 30.0:
            raise ValueError(f"sequence.speed must satisfy 0 <= min <= max <= 30 m/s, got {speed!r}")
        self.frames, self.dt, self.speed = int(frames), float(dt), (lo, hi)

    def fingerprint_config(self) -> dict:
        return super().fingerprint_config()  # the cache holds the current frames, which are SynthRoad's

    def ego_speed(self, index: int) -> float:
        """The ego speed (m/s) of item ``index``."""
        ss = np.random.SeedSequence(self.scene_seed(index), spawn_key=(_SPEED_KEY,))
        return float(np.random.default_rng(ss).uniform(*self.speed))

    def previous_poses(self, index: int, scene: Scene | None = None) -> list[tuple[float, float, float]]:
        """Poses ``(x, y, yaw)`` of the previous ``frames`` key frames in the current ego frame (t-1
        first)."""
        scene = scene if scene is not None else self.scene(index)
        v = self.ego_speed(index)
        return lane_poses(scene, [v * self.dt * k for k in range(1, self.frames + 1)])

    def __getitem__(self, index: int) -> dict:
        item = super().__getitem__(index)
        i = item["meta"]["index"]
        scene = self.scene(i)
        poses = self.previous_poses(i, scene)
        res = self.render_options["resolution"]
        scenes = [transform_scene(scene, p, res) for p in poses]
        frames = [self.renderer.render(s) for s in scenes]
        imgs = torch.from_numpy(np.stack(frames)).permute(0, 1, 4, 2, 3).float().div_(255.0)
        prev_T_ego = np.stack([np.linalg.inv(pose_matrix(*p)) for p in poses]).astype(np.float32)
        item["prev_images"] = imgs.contiguous()
        item["prev_T_ego"] = torch.from_numpy(prev_T_ego)
        meta = {**item["meta"], "speed": self.ego_speed(i), "dt": self.dt}
        item["meta"] = {**meta, **self._instance_ids(item, scenes, poses)}
        return item

    def _instance_ids(self, item: dict, scenes: list[Scene], poses: list) -> dict:
        """``gt_ids`` of the current frame and ``prev_gt`` (pts, labels, ids) of the previous frames."""
        prev = [extract_gt(s, self.window) for s in scenes]
        current = (item["gt_pts"], np.asarray(item["gt_labels"], dtype=np.int64))
        ids = link_instances([current, *prev], [np.eye(4), *(pose_matrix(*p) for p in poses)])
        prev_gt = [{"pts": g[0], "labels": g[1], "ids": k} for g, k in zip(prev, ids[1:])]
        return {"gt_ids": ids[0], "prev_gt": prev_gt}

    def __repr__(self) -> str:
        return super().__repr__()[:-1] + f", {self.frames} previous frames every {self.dt:g} s)"
