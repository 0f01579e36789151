"""What the real-data loaders (nuScenes, Argoverse 2) share: poses, the cached sample index and how bad
samples are dropped while it is built, the torch Dataset over index records and the Lightning data module.

An *index* is built once per (root, split, cameras, window) by scanning the data set's tables or logs and
computing each sample's ego-frame map GT; it is a JSON file written atomically into ``cache_dir`` and reused
while the scanned files keep their sizes and modification times. A record holds, per camera in rig order,
the image file (relative to the root), its size, the camera matrix for that size and ``ego_T_cam`` in the
key frame's ego frame, the GT instances and, where the root has one, the key frame's ``lidar`` file with its
``ego_T_lidar`` (the depth targets, :mod:`~safemap_geo.data.real.lidar`).

Bad data is never silent: a sample with a missing or corrupt file or a dangling token raises a
ValueError naming the file or token, unless ``skip_missing``; then it is dropped, counted per reason in the
index's ``dropped`` and logged once per reason when a data set opens the index (:class:`Drops`,
:mod:`~safemap_geo.data.real.drops`). An index with no samples is an error (:func:`require_samples`).
Images: :mod:`~safemap_geo.data.real.images`.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from kornia.geometry.conversions import quaternion_to_rotation_matrix, rotation_matrix_to_quaternion
from lightning.pytorch import LightningDataModule
from torch.utils.data import Dataset

from safemap_geo.data.batching import SplitLoaders
from safemap_geo.data.real.drops import BadSample, Drops, log_drops, require_samples
from safemap_geo.data.real.images import decode_image, image_scales
from safemap_geo.data.real.lidar import depth_shape, record_depth
from safemap_geo.data.real.sequence import check_sequence, frame_gt, sequence_chains, sequence_poses
from safemap_geo.data.real.splits import check_split_scheme
from safemap_geo.geometry import check_image_size, scale_intrinsics
from safemap_geo.utils.io import atomic_write_json

__all__ = [
    "BadSample",
    "Drops",
    "RealDataModule",
    "RealDataset",
    "index_key",
    "load_or_build_index",
    "matrix_quaternion",
    "pose_matrix",
    "require_samples",
]

log = logging.getLogger(__name__)
INDEX_SCHEMA = 4  # bumped when the records or their GT rules change (4: the records name the LiDAR file)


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


def index_key(
    fmt: str,
    root: Path,
    split: str,
    cameras: Sequence[str],
    window,
    skip_missing: bool,
    split_scheme: str = "official",
    **extra,
) -> dict:
    """What identifies a source's index besides its files: format, root, split, cameras, GT window,
    ``skip_missing``, the split scheme and the source's own ``extra`` (nuScenes' version, ``lidar_depth``).
    The scheme is part of the key only when it is not ``official``, so indexes of the official splits keep
    their keys."""
    key = {
        "format": fmt,
        "root": str(Path(root).resolve()),
        **extra,
        "split": split,
        "cameras": list(cameras),
        "window": [list(w) for w in window],
        "skip_missing": bool(skip_missing),
    }
    if check_split_scheme(split_scheme) != "official":
        key["split_scheme"] = split_scheme
    return key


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
        size: use only the first ``size`` items (None: all).
        sequence: ``{frames: T}``: items with the ``T`` previous frames of their scene
            (:mod:`~safemap_geo.data.real.sequence`); None: single frames.
        lidar_depth: items carry ``depth`` from the record's LiDAR file (:mod:`~safemap_geo.data.real.lidar`);
            a file that fails to read raises, or with ``skip_missing`` gives all-zero depth (no targets),
            counted in :attr:`load_failures`.

    Items: ``images`` (N, 3, H, W) float32 in [0, 1]; ``intrinsics`` (N, 3, 3) and ``ego_T_cam`` (N, 4, 4)
    float32; ``camera_names``; ``gt_pts`` (list of (P, 2) float32, metres, ego frame); ``gt_labels`` (K,)
    int64; ``view_mask`` (N,) bool; ``meta`` (``index``, ``token``, ``scene``, ``gt_ids`` (K,) int64); with
    ``sequence`` also ``prev_images``, ``prev_T_ego`` and ``meta["prev_gt"]``; with ``lidar_depth`` also
    ``depth`` (N, ceil(H / 8), ceil(W / 8)) float16, SynthRoad's depth targets (0: no point).
    """

    def __init__(
        self,
        root: str | os.PathLike,
        index: Mapping[str, Any],
        image_size: Sequence[int],
        pad: bool = False,
        skip_missing: bool = False,
        size: int | None = None,
        sequence: Mapping[str, Any] | None = None,
        lidar_depth: bool = False,
    ) -> None:
        self.root, self.format = Path(root), str(index.get("format", ""))
        self.lidar_depth = bool(lidar_depth)
        self.cameras = tuple(index["cameras"])
        self.frames = check_sequence(sequence)
        self.samples = list(index["samples"])
        self.chains = sequence_chains(self.samples, self.frames)[: None if size is None else int(size)]
        self.dropped = dict(index.get("dropped", {}))
        self.image_size = check_image_size(image_size)
        self.pad, self.skip_missing = bool(pad), bool(skip_missing)
        self.load_failures = 0
        log_drops(index, f"{index.get('format', 'data')} {index.get('split', '')}".strip())

    def __len__(self) -> int:
        return len(self.chains)

    def _views(self, rec: Mapping[str, Any]) -> tuple[torch.Tensor, torch.Tensor, np.ndarray]:
        """A record's ``(images (N, 3, H, W), intrinsics (N, 3, 3) float64, view mask (N,) bool)``."""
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
                scales[:, i] = image_scales(cam["width"], cam["height"], self.image_size, self.pad)[2:]
        sx, sy = torch.from_numpy(scales)
        Ks = scale_intrinsics(torch.tensor([c["K"] for c in rec["cameras"]], dtype=torch.float64), sx, sy)
        return torch.from_numpy(images).permute(0, 3, 1, 2).float().div_(255.0), Ks, mask

    def __getitem__(self, index: int) -> dict:
        chain = self.chains[index]
        rec = self.samples[chain[0]]
        tensor, Ks, mask = self._views(rec)
        gt = frame_gt(rec)
        item = {
            "images": tensor,
            "intrinsics": Ks.float(),
            "ego_T_cam": torch.tensor([c["ego_T_cam"] for c in rec["cameras"]], dtype=torch.float32),
            "camera_names": self.cameras,
            "gt_pts": gt["pts"],
            "gt_labels": torch.as_tensor(gt["labels"]),
            "meta": {"index": int(index), "token": rec["token"], "scene": rec["scene"], "gt_ids": gt["ids"]},
        }
        if not mask.all():
            item["view_mask"] = torch.from_numpy(mask)
        if self.lidar_depth:
            item["depth"] = torch.from_numpy(self._depth(rec, Ks.numpy()))
        if self.frames:
            item.update(self._previous(rec, [self.samples[j] for j in chain[1:]], item["meta"]))
        return item

    def _depth(self, rec: Mapping[str, Any], Ks: np.ndarray) -> np.ndarray:
        """A record's depth targets (N, h_d, w_d) float16; all zero for an unreadable file with
        ``skip_missing`` (counted in :attr:`load_failures`)."""
        try:
            return record_depth(self.root, self.format, rec, Ks, self.image_size, self.pad)
        except ValueError:
            if not self.skip_missing:
                raise
            self.load_failures += 1
            return np.zeros((len(self.cameras), *depth_shape(self.image_size)), dtype=np.float16)

    def _previous(self, rec: Mapping[str, Any], previous: list, meta: dict) -> dict:
        """The sequence fields of an item (:mod:`~safemap_geo.data.real.sequence`); ``meta`` gains
        ``prev_gt``."""
        views = [self._views(p) for p in previous]
        meta["prev_gt"] = [frame_gt(p) for p in previous]
        out = {
            "prev_images": torch.stack([v[0] for v in views]),
            "prev_T_ego": torch.from_numpy(sequence_poses(rec, previous)),
        }
        masks = np.stack([v[2] for v in views])
        if not masks.all():
            out["prev_view_mask"] = torch.from_numpy(masks)
        return out


class RealDataModule(SplitLoaders, LightningDataModule):
    """Train / val / test loaders over a real data set; a source sets :attr:`dataset_class` and :attr:`layout`
    and adds only the arguments of its own (nuScenes' ``version``).

    Args:
        root: the data set's root (required).
        train_split, val_split, test_split: the source's split names (nuScenes test has no map labels, so
            ``test`` reads ``val``).
        split_scheme: ``official`` (the data set's own splits) or ``disjoint`` (geographically disjoint
            ``train`` / ``val``, :mod:`~safemap_geo.data.real.splits`).
        image_size: (H, W) of the images; None: the source's default.
        cameras: camera names in rig order; None: the source's cameras.
        cache_dir: where the sample index is kept (None: rebuilt for every data set).
        skip_missing: drop (and count) samples with missing / corrupt files instead of raising.
        batch_size, num_workers, seed, shuffle, pin_memory, persistent_workers: as
            :class:`~safemap_geo.data.SynthRoadDataModule`.
        train_size, val_size, test_size: use only the first N items of a split (None: all).
        sequence: ``{frames: T}``: items with the previous ``T`` frames of their scene / log
            (:mod:`~safemap_geo.data.real.sequence`; C-mAP, temporal models); None: single frames.
        lidar_depth: items carry ``depth`` targets from the key frame's LiDAR points (a file read per
            sample; off by default, as only depth supervision uses them); a sample without a whole LiDAR
            file is bad data (an error, or dropped and counted with ``skip_missing``).
        **source: the source's own data-set arguments.
    """

    #: the source's data set: ``dataset_class(root, split, ..., **source)``, with
    #: ``check_split(name, scheme)``
    dataset_class: type[RealDataset]
    #: what the root holds, for the error when it is missing
    layout: str

    def __init__(
        self,
        root: str,
        train_split: str = "train",
        val_split: str = "val",
        test_split: str = "val",
        split_scheme: str = "official",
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
        sequence: Mapping[str, Any] | None = None,
        lidar_depth: bool = False,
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
        scheme = check_split_scheme(str(split_scheme))
        for name in self.splits.values():
            self.dataset_class.check_split(name, scheme)
        options = {"image_size": image_size, "cameras": cameras}
        self.dataset_kwargs = {k: tuple(v) for k, v in options.items() if v is not None}
        self.dataset_kwargs.update(source, cache_dir=None if cache_dir in (None, "") else str(cache_dir))
        self.dataset_kwargs.update(skip_missing=bool(skip_missing), split_scheme=scheme)
        self.dataset_kwargs["lidar_depth"] = bool(lidar_depth)
        if sequence is not None:
            check_sequence(sequence)
            self.dataset_kwargs["sequence"] = {str(k): v for k, v in dict(sequence).items()}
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
