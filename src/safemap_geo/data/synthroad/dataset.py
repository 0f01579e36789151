"""SynthRoad: a procedural multi-camera driving benchmark with vectorized HD-map ground truth.

``SynthRoad(split, size, seed)[i]`` is deterministic per ``(seed, split, i)`` and rendered on the fly
(optionally cached on disk). Scene seeds come from ``numpy.random.SeedSequence(seed, spawn_key=(split key,
index))``, so train, val and test never share a scene.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from safemap_geo.data.cache import CachedSample, SampleCache
from safemap_geo.data.depth_targets import DEPTH_STRIDE
from safemap_geo.data.map_gt import CLASSES, WINDOW
from safemap_geo.data.synthroad.gt import extract_gt
from safemap_geo.data.synthroad.render import SceneRenderer
from safemap_geo.data.synthroad.scene import Scene, SceneConfig, generate_scene
from safemap_geo.geometry import CameraRig, check_image_size

__all__ = [
    "SynthRoad",
    "SPLITS",
    "DEFAULT_IMAGE_SIZE",
    "RENDERER_VERSION",
    "scene_seed",
    "resolve_rig",
]

SPLITS: tuple[str, ...] = ("train", "val", "test")
#: the rendered image size (H, W) when none is given: 128 x 352, what the configs train on
DEFAULT_IMAGE_SIZE: tuple[int, int] = (128, 352)
RENDERER_VERSION = "synthroad-2"  # 2: cache entries hold the depth targets
_SPLIT_KEYS = {"train": 0x5452, "val": 0x5641, "test": 0x5445}


def _check_split(split: str) -> str:
    if split not in _SPLIT_KEYS:
        raise ValueError(f"unknown split {split!r}; valid splits are {list(SPLITS)}")
    return split


def scene_seed(seed: int, split: str, index: int) -> int:
    """The scene seed (a 64-bit int) of sample ``index`` of ``split`` under the dataset ``seed``."""
    _check_split(split)
    if int(seed) < 0 or int(index) < 0:
        raise ValueError(f"seed and index must be >= 0, got seed={seed}, index={index}")
    ss = np.random.SeedSequence(int(seed), spawn_key=(_SPLIT_KEYS[split], int(index)))
    a, b = ss.generate_state(2, dtype=np.uint32)
    return (int(a) << 32) | int(b)


def resolve_rig(rig: CameraRig | str | None, image_size=None) -> CameraRig:
    """The rig at the rendered size: a :class:`CameraRig`, a preset name (``nuscenes``, ``argoverse2``) or
    ``None`` (nuScenes), resized to ``image_size`` (default: the rig's own size for a given rig, else
    :data:`DEFAULT_IMAGE_SIZE`)."""
    size = check_image_size(image_size)
    if rig is None:
        rig = "nuscenes"
    if isinstance(rig, str):
        return CameraRig.preset(rig, size or DEFAULT_IMAGE_SIZE)
    if not isinstance(rig, CameraRig):
        raise ValueError(f"rig must be a CameraRig, a preset name or None, got {type(rig).__name__}")
    return rig.resized(*size) if size is not None and tuple(rig.image_size) != size else rig


class SynthRoad(Dataset):
    """The SynthRoad data set: ``size`` samples of one split.

    Args:
        split: ``train``, ``val`` or ``test``.
        size: number of samples (>= 0).
        seed: dataset seed (>= 0).
        rig: :class:`CameraRig`, preset name or ``None`` (nuScenes); see :func:`resolve_rig`.
        image_size: ``(H, W)`` of the rendered images.
        cache_dir: optional on-disk cache folder.
        cache_max_gb: bound on the cache folder's size in GB (least recently used entries are removed); None:
            unbounded.
        occluders: vehicles, poles and facades on/off (the roads and GT do not change); None: the
            ``scene_config``'s setting (on by default).
        texture_strength, lighting_jitter, sensor_noise: appearance knobs (1 = default, 0 = off).
        window: map window ``((x_min, x_max), (y_min, y_max))`` metres of the GT.
        scene_config: the scene distribution (:class:`SceneConfig` or a mapping of its fields).
        raster_resolution: ground raster resolution (m/px).

    Items (``ds[i]``): ``images`` (N, 3, H, W) float32 in [0, 1]; ``intrinsics`` (N, 3, 3) float32 for the
    rendered size; ``ego_T_cam`` (N, 4, 4) float32; ``camera_names`` tuple of N; ``gt_pts`` list of K
    float32 arrays (P_k, 2) (metres, ego frame); ``gt_labels`` (K,) int64 (0 divider, 1 ped_crossing,
    2 boundary); ``depth`` (N, ceil(H / 8), ceil(W / 8)) float16, the camera-frame depth (m) of the nearest
    surface each 8 x 8 patch shows, 0 for sky (:data:`DEPTH_STRIDE`, :mod:`~.depth`); ``meta`` dict
    (``scene_seed``, ``seed``, ``split``, ``index``); the layout facts are ``ds.scene(i).info``.
    """

    classes: tuple[str, ...] = CLASSES

    def __init__(
        self,
        split: str,
        size: int,
        seed: int = 0,
        rig: CameraRig | str | None = None,
        image_size: Sequence[int] | None = None,
        cache_dir: str | Path | None = None,
        *,
        cache_max_gb: float | None = None,
        occluders: bool | None = None,
        texture_strength: float = 1.0,
        lighting_jitter: float = 1.0,
        sensor_noise: float = 1.0,
        window=WINDOW,
        scene_config: SceneConfig | Mapping | None = None,
        raster_resolution: float = 0.1,
    ) -> None:
        self.split = _check_split(split)
        if int(size) != size or size < 0:
            raise ValueError(f"size must be an integer >= 0, got {size!r}")
        if int(seed) != seed or seed < 0:
            raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
        self.size, self.seed = int(size), int(seed)
        self.rig = resolve_rig(rig, image_size)
        self.image_size = tuple(self.rig.image_size)
        (x0, x1), (y0, y1) = window
        if not (x0 < x1 and y0 < y1):
            raise ValueError(
                f"window must be ((x_min, x_max), (y_min, y_max)) with min < max, got {window!r}"
            )
        self.window = ((float(x0), float(x1)), (float(y0), float(y1)))
        if isinstance(scene_config, dict | Mapping):  # e.g. from a Hydra config
            scene_config = SceneConfig(
                **{
                    k: tuple(v) if isinstance(v, Sequence) and not isinstance(v, str) else v
                    for k, v in dict(scene_config).items()
                }
            )
        if scene_config is not None and not isinstance(scene_config, SceneConfig):
            raise ValueError(
                f"scene_config must be a SceneConfig or a mapping, got {type(scene_config).__name__}"
            )
        base = scene_config or SceneConfig()
        if occluders is not None:
            base = SceneConfig(**{**base.__dict__, "occluders": bool(occluders)})
        self.scene_config = base
        self.render_options = {
            "resolution": float(raster_resolution),
            "extent": tuple(float(e) for e in self.scene_config.extent),
            "texture_strength": float(texture_strength),
            "lighting_jitter": float(lighting_jitter),
            "sensor_noise": float(sensor_noise),
        }
        self._renderer: SceneRenderer | None = None
        self._intrinsics = self.rig.intrinsics.float()
        self._ego_T_cam = self.rig.ego_T_cam.float()
        self.cache = None
        if cache_max_gb is not None and not (isinstance(cache_max_gb, int | float) and cache_max_gb > 0):
            raise ValueError(f"cache_max_gb must be a positive number of GB or None, got {cache_max_gb!r}")
        if cache_dir is not None:
            max_bytes = None if cache_max_gb is None else int(float(cache_max_gb) * 2**30)
            self.cache = SampleCache(cache_dir, self.fingerprint_config(), max_bytes=max_bytes)

    # ------------------------------------------------------------------ identity
    def fingerprint_config(self) -> dict:
        """Everything that determines a sample's content apart from (split, index)."""
        cfg = dict(sorted(self.scene_config.__dict__.items()))
        return {
            "version": RENDERER_VERSION,
            "seed": self.seed,
            "image_size": list(self.image_size),
            "rig": self.rig.fingerprint(),
            "window": [list(w) for w in self.window],
            "render": self.render_options,
            "scene": hashlib.sha1(repr(cfg).encode()).hexdigest()[:16],
        }

    @property
    def renderer(self) -> SceneRenderer:
        """The renderer (built lazily, so a pickled data set stays small)."""
        if self._renderer is None:
            self._renderer = SceneRenderer(self.rig, **self.render_options)
        return self._renderer

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_renderer"] = None
        return state

    def __len__(self) -> int:
        return self.size

    def _check_index(self, index: int) -> int:
        if isinstance(index, bool) or not isinstance(index, int | np.integer):
            raise TypeError(f"SynthRoad indices must be integers, got {type(index).__name__}")
        i = int(index)
        if i < 0:
            i += self.size
        if not 0 <= i < self.size:
            raise IndexError(f"index {index} out of range for SynthRoad({self.split!r}) of size {self.size}")
        return i

    def scene_seed(self, index: int) -> int:
        """The scene seed of sample ``index``."""
        return scene_seed(self.seed, self.split, self._check_index(index))

    def scene(self, index: int) -> Scene:
        """The (ego-frame) scene of sample ``index``."""
        return generate_scene(self.scene_seed(index), self.scene_config)

    # ------------------------------------------------------------------ samples
    def render_uint8(self, index: int) -> tuple[np.ndarray, list[np.ndarray], np.ndarray, Scene | None]:
        """``(images (N, H, W, 3) uint8, gt_pts, gt_labels, scene)`` of one sample (scene None on a cache
        hit)."""
        sample, scene = self.render_sample(index)
        return sample.images, sample.gt_pts, sample.gt_labels, scene

    def render_sample(self, index: int) -> tuple[CachedSample, Scene | None]:
        """``(sample, scene)``: the images, GT and depth targets of one sample, from the cache or rendered
        (then stored); the scene is None on a cache hit."""
        i = self._check_index(index)
        if self.cache is not None:
            hit = self.cache.load(self.split, i)
            if (
                hit is not None
                and hit.images.shape == (len(self.rig), *self.image_size, 3)
                and hit.depth is not None
            ):
                return hit, None
        sc = self.scene(i)
        gt_pts, gt_labels = extract_gt(sc, self.window)
        images, depth = self.renderer.render_views(sc, depth_stride=DEPTH_STRIDE)
        if self.cache is not None:
            self.cache.save(self.split, i, images, gt_pts, gt_labels, depth)
        return CachedSample(images, gt_pts, gt_labels, depth), sc

    def __getitem__(self, index: int) -> dict:
        i = self._check_index(index)
        (images, gt_pts, gt_labels, depth), _ = self.render_sample(i)
        tensor = torch.empty((images.shape[0], 3, *images.shape[1:3]), dtype=torch.float32)
        tensor.copy_(torch.from_numpy(images).permute(0, 3, 1, 2)).div_(255.0)
        meta = {
            "scene_seed": scene_seed(self.seed, self.split, i),
            "seed": self.seed,
            "split": self.split,
            "index": i,
        }
        return {
            "images": tensor,
            "intrinsics": self._intrinsics.clone(),
            "ego_T_cam": self._ego_T_cam.clone(),
            "camera_names": tuple(self.rig.names),
            "gt_pts": [np.asarray(p, dtype=np.float32) for p in gt_pts],
            "gt_labels": torch.as_tensor(np.asarray(gt_labels, dtype=np.int64)),
            "depth": torch.from_numpy(np.asarray(depth, dtype=np.float16)),
            "meta": meta,
        }

    def __repr__(self) -> str:
        h, w = self.image_size
        return (
            f"SynthRoad(split={self.split!r}, size={self.size}, seed={self.seed}, {len(self.rig)} cameras, "
            f"{h}x{w})"
        )
