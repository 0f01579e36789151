"""What the real-data loaders (nuScenes, Argoverse 2) share: JPEG decoding, the cached sample index, the
torch Dataset over index records and the Lightning data module.

An *index* is built once per (root, split, cameras, window) by scanning the data set's tables or logs and
computing each sample's ego-frame map GT; it is a JSON file written atomically into ``cache_dir`` and reused
while the scanned files keep their sizes and modification times. A record holds, per camera in rig order,
the image file (relative to the root), its size, the camera matrix for that size and ``ego_T_cam`` in the
key frame's ego frame, plus the GT instances.

Images are decoded with OpenCV at a reduced size where the target allows (``IMREAD_REDUCED_COLOR_2/4/8``),
resized to ``image_size`` (bilinear for the mild rest of the scaling) with the camera matrix scaled
(:func:`~safemap_geo.geometry.scale_intrinsics`); an image whose aspect differs from the target's (Argoverse
2's portrait front camera) is scaled to fit and zero-padded at the bottom and right, so its camera matrix
keeps one scale (MapTR pads the same way).
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from kornia.geometry.conversions import quaternion_to_rotation_matrix, rotation_matrix_to_quaternion
from lightning.pytorch import LightningDataModule
from torch.utils.data import Dataset

from safemap_geo.data.batching import SplitLoaders
from safemap_geo.geometry import check_image_size, scale_intrinsics
from safemap_geo.utils.io import atomic_write_json

__all__ = [
    "RealDataModule",
    "RealDataset",
    "check_jpeg",
    "decode_image",
    "fit_image",
    "load_or_build_index",
    "matrix_quaternion",
    "pose_matrix",
]

log = logging.getLogger(__name__)
INDEX_SCHEMA = 1
_REDUCED = ((8, cv2.IMREAD_REDUCED_COLOR_8), (4, cv2.IMREAD_REDUCED_COLOR_4), (2, cv2.IMREAD_REDUCED_COLOR_2))


def pose_matrix(rotation: Sequence[float], translation: Sequence[float]) -> np.ndarray:
    """The (4, 4) transform of a quaternion ``rotation`` (w, x, y, z) and a ``translation`` (m)."""
    q = torch.tensor([float(v) for v in rotation], dtype=torch.float64)
    if q.shape != (4,) or not torch.isfinite(q).all() or float(q.norm()) < 1e-9:
        raise ValueError(f"rotation must be a non-zero quaternion (w, x, y, z), got {list(rotation)}")
    T = np.eye(4)
    T[:3, :3] = quaternion_to_rotation_matrix(q / q.norm()).numpy()
    T[:3, 3] = np.asarray(translation, dtype=np.float64)
    return T


def matrix_quaternion(T: np.ndarray) -> list[float]:
    """The quaternion (w, x, y, z), w >= 0, of the rotation of a (3, 3) or (4, 4) transform."""
    q = rotation_matrix_to_quaternion(torch.as_tensor(np.asarray(T)[:3, :3], dtype=torch.float64)[None])[0]
    q = q if float(q[0]) >= 0 else -q
    return [float(v) for v in q]


def check_jpeg(path: Path) -> str | None:
    """None when ``path`` is a JPEG with start and end markers, else the problem (``missing`` /
    ``corrupt``)."""
    try:
        size = path.stat().st_size
        if size < 4:
            return "corrupt"
        with open(path, "rb") as f:
            head = f.read(2)
            f.seek(-2, os.SEEK_END)
            tail = f.read(2)
    except FileNotFoundError:
        return "missing"
    except OSError:
        return "corrupt"
    return None if head == b"\xff\xd8" and tail == b"\xff\xd9" else "corrupt"


def fit_image(width: int, height: int, size: tuple[int, int]) -> tuple[float, int, int]:
    """``(scale, w, h)``: the one scale that fits a ``width x height`` image into ``size`` (H, W), and the
    scaled size (the rest of the target is padding)."""
    th, tw = size
    s = min(tw / width, th / height)
    return s, min(tw, round(width * s)), min(th, round(height * s))


def decode_image(
    path: Path, width: int, height: int, size: tuple[int, int], pad: bool = False
) -> tuple[np.ndarray, float, float]:
    """Decode a JPEG of ``width x height`` to RGB uint8 ``size`` (H, W); returns ``(image, sx, sy)``.

    OpenCV decodes at the largest reduction (8, 4, 2) that keeps both sides at least the target's, then
    resizes (bilinear when the remaining factor is at least 1/2 on both axes, else ``INTER_AREA``). With
    ``pad`` the aspect is kept (:func:`fit_image`, zero padding bottom/right), else the image is stretched to
    ``size``. ``(sx, sy)`` are the scales of the image content.

    Raises:
        ValueError: the file is missing, cannot be decoded, or is not ``width x height``.
    """
    th, tw = size
    if pad:
        s, w, h = fit_image(width, height, size)
        sx = sy = s
    else:
        w, h, sx, sy = tw, th, tw / width, th / height
    flag, factor = cv2.IMREAD_COLOR, 1
    for r, f in _REDUCED:
        if width % r == 0 and height % r == 0 and width // r >= w and height // r >= h:
            flag, factor = f, r
            break
    img = cv2.imread(str(path), flag) if path.is_file() else None
    if img is None:
        problem = "missing" if not path.is_file() else "not a decodable JPEG (corrupt file)"
        raise ValueError(f"image {path}: {problem}")
    if img.shape[:2] != (height // factor, width // factor):
        raise ValueError(
            f"image {path}: decoded size {img.shape[1] * factor}x{img.shape[0] * factor} (W x H), "
            f"the index says {width}x{height}"
        )
    if img.shape[:2] != (h, w):
        # after a reduced decode the rest of the scaling is mild: bilinear is ~4x cheaper than INTER_AREA and
        # does not alias above a factor 1/2; a stronger reduction averages (INTER_AREA)
        mild = w >= img.shape[1] / 2 and h >= img.shape[0] / 2
        img = cv2.resize(img, (w, h), interpolation=cv2.INTER_LINEAR if mild else cv2.INTER_AREA)
    img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    if (h, w) != (th, tw):
        out = np.zeros((th, tw, 3), dtype=np.uint8)
        out[:h, :w] = img
        img = out
    return img, sx, sy


def _stamp(paths: Sequence[Path]) -> list:
    """Sizes and modification times of the files an index was built from (it is rebuilt when they change)."""
    out = []
    for p in paths:
        st = p.stat()
        out.append([str(p), st.st_size, int(st.st_mtime_ns)])
    return out


def load_or_build_index(
    cache_dir: str | os.PathLike | None,
    key: Mapping[str, Any],
    sources: Sequence[Path],
    build: Callable[[], dict],
) -> dict:
    """The index for ``key``: read from ``cache_dir`` when built before from unchanged ``sources``, else
    ``build()`` it and write it atomically (``cache_dir`` None: build every time)."""
    stamp = _stamp(sources)
    ident = {"schema": INDEX_SCHEMA, **key, "sources": stamp}
    digest = hashlib.sha1(json.dumps(ident, sort_keys=True).encode()).hexdigest()[:16]
    path = None
    if cache_dir not in (None, ""):
        path = (
            Path(cache_dir) / "index" / f"{key.get('format', 'data')}-{key.get('split', 'all')}-{digest}.json"
        )
        if path.is_file():
            try:
                with open(path, encoding="utf-8") as f:
                    index = json.load(f)
                if index.get("ident") == digest:
                    return index
            except (OSError, ValueError):
                log.warning("index %s unreadable; rebuilding", path)
    index = build()
    index["ident"] = digest
    if path is not None:
        atomic_write_json(path, index, indent=None)
        log.info("index of %d samples written to %s", len(index["samples"]), path)
    return index


def progress(items: Sequence, desc: str):
    """``items`` with a progress bar when tqdm is installed (it comes with Lightning)."""
    try:
        from tqdm.auto import tqdm
    except ImportError:  # pragma: no cover
        return items
    return tqdm(items, desc=desc, leave=False, disable=len(items) < 2)


class RealDataset(Dataset):
    """Samples of an index (:func:`load_or_build_index`) as SynthRoad-style items.

    Args:
        root: the data set's root (image paths in the index are relative to it).
        index: the index dict (``cameras``, ``samples``, ``dropped``).
        image_size: (H, W) of the returned images.
        pad: keep each image's aspect and zero-pad (True) or stretch to ``image_size``.
        skip_missing: a view whose image cannot be decoded is black and marked missing in ``view_mask``
            (counted in :attr:`load_failures`) instead of raising.
        size: use only the first ``size`` samples (None: all).

    Items: ``images`` (N, 3, H, W) float32 in [0, 1]; ``intrinsics`` (N, 3, 3) and ``ego_T_cam`` (N, 4, 4)
    float32; ``camera_names``; ``gt_pts`` (list of (P, 2) float32, metres, ego frame); ``gt_labels`` (K,)
    int64; ``view_mask`` (N,) bool; ``meta`` (``index``, ``token``, ``scene``).
    """

    def __init__(
        self,
        root: str | os.PathLike,
        index: Mapping[str, Any],
        image_size: Sequence[int],
        pad: bool = False,
        skip_missing: bool = False,
        size: int | None = None,
    ) -> None:
        self.root = Path(root)
        self.cameras = tuple(index["cameras"])
        self.samples = list(index["samples"])[: None if size is None else int(size)]
        self.dropped = dict(index.get("dropped", {}))
        self.image_size = check_image_size(image_size)
        self.pad, self.skip_missing = bool(pad), bool(skip_missing)
        self.load_failures = 0

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, index: int) -> dict:
        rec = self.samples[index]
        n = len(self.cameras)
        h, w = self.image_size
        images = np.zeros((n, h, w, 3), dtype=np.uint8)
        scales = np.ones((2, n), dtype=np.float64)
        mask = np.ones(n, dtype=bool)
        for i, cam in enumerate(rec["cameras"]):
            try:
                images[i], scales[0, i], scales[1, i] = decode_image(
                    self.root / cam["file"], cam["width"], cam["height"], self.image_size, self.pad
                )
            except ValueError:
                if not self.skip_missing:
                    raise
                self.load_failures += 1
                mask[i] = False
                fit = fit_image(cam["width"], cam["height"], self.image_size)[0]
                scales[:, i] = (fit, fit) if self.pad else (w / cam["width"], h / cam["height"])
        sx, sy = torch.from_numpy(scales)
        Ks = scale_intrinsics(torch.tensor([c["K"] for c in rec["cameras"]], dtype=torch.float64), sx, sy)
        tensor = torch.from_numpy(images).permute(0, 3, 1, 2).float().div_(255.0)
        item = {
            "images": tensor,
            "intrinsics": Ks.float(),
            "ego_T_cam": torch.tensor([c["ego_T_cam"] for c in rec["cameras"]], dtype=torch.float32),
            "camera_names": self.cameras,
            "gt_pts": [np.asarray(p, dtype=np.float32).reshape(-1, 2) for p in rec["gt_pts"]],
            "gt_labels": torch.as_tensor(np.asarray(rec["gt_labels"], dtype=np.int64)),
            "meta": {"index": int(index), "token": rec["token"], "scene": rec["scene"]},
        }
        if not mask.all():
            item["view_mask"] = torch.from_numpy(mask)
        return item


class RealDataModule(SplitLoaders, LightningDataModule):
    """Train / val / test loaders over a real data set; a source sets :attr:`dataset_class` and :attr:`layout`
    and adds only the arguments of its own (nuScenes' ``version``).

    Args:
        root: the data set's root (required).
        train_split, val_split, test_split: the source's split names (nuScenes test has no map labels, so
            ``test`` reads ``val``).
        image_size: (H, W) of the images; None: the source's default.
        cameras: camera names in rig order; None: the source's cameras.
        cache_dir: where the sample index is kept (None: rebuilt for every data set).
        skip_missing: drop (and count) samples with missing / corrupt files instead of raising.
        batch_size, num_workers, seed, shuffle, pin_memory, persistent_workers: as
            :class:`~safemap_geo.data.SynthRoadDataModule`.
        train_size, val_size, test_size: use only the first N samples of a split (None: all).
        **source: the source's own data-set arguments.
    """

    #: the source's data set: ``dataset_class(root, split, ..., **source)``, with ``check_split(name)``
    dataset_class: type[RealDataset]
    #: what the root holds, for the error when it is missing
    layout: str

    def __init__(
        self,
        root: str,
        train_split: str = "train",
        val_split: str = "val",
        test_split: str = "val",
        image_size: Sequence[int] | None = None,
        cameras: Sequence[str] | None = None,
        cache_dir: str | None = None,
        skip_missing: bool = False,
        batch_size: int = 8,
        num_workers: int = 0,
        seed: int = 0,
        shuffle: bool = True,
        train_size: int | None = None,
        val_size: int | None = None,
        test_size: int | None = None,
        pin_memory: bool = False,
        persistent_workers: bool = False,
        **source: Any,
    ) -> None:
        super().__init__()
        if root in (None, "", "???"):
            raise ValueError(f"data.root is required: {self.layout}")
        if int(batch_size) < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        if int(num_workers) < 0:
            raise ValueError(f"num_workers must be >= 0, got {num_workers}")
        self.root = str(root)
        self.splits = {"train": str(train_split), "val": str(val_split), "test": str(test_split)}
        for name in self.splits.values():
            self.dataset_class.check_split(name)
        options = {"image_size": image_size, "cameras": cameras}
        self.dataset_kwargs = {k: tuple(v) for k, v in options.items() if v is not None}
        self.dataset_kwargs.update(source, cache_dir=None if cache_dir in (None, "") else str(cache_dir))
        self.dataset_kwargs["skip_missing"] = bool(skip_missing)
        self.batch_size, self.num_workers, self.seed = int(batch_size), int(num_workers), int(seed)
        self.shuffle, self.pin_memory = bool(shuffle), bool(pin_memory)
        self.persistent_workers = bool(persistent_workers) and self.num_workers > 0
        self.sizes = {"train": train_size, "val": val_size, "test": test_size}
        self.datasets: dict[str, RealDataset] = {}

    def dataset(self, split: str) -> RealDataset:
        """The data set of one split (index built or read on first use)."""
        if split not in self.sizes:
            raise ValueError(f"unknown split {split!r}; valid splits are {list(self.sizes)}")
        if split not in self.datasets:
            self.datasets[split] = self.dataset_class(
                self.root, self.splits[split], size=self.sizes[split], **self.dataset_kwargs
            )
        return self.datasets[split]

    def setup(self, stage: str | None = None) -> None:
        splits = {"fit": ("train", "val"), "validate": ("val",), "test": ("test",), "predict": ("test",)}
        for split in splits.get(stage, ("train", "val", "test")):
            self.dataset(split)
