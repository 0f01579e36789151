"""Batching of SynthRoad samples and the Lightning data module."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import torch
from lightning.pytorch import LightningDataModule
from torch.utils.data import DataLoader

from safemap_geo.data.dataset import DEFAULT_IMAGE_SIZE, SynthRoad, resolve_rig
from safemap_geo.data.sequence import SynthRoadSequence, collate_sequence
from safemap_geo.geometry import CameraRig

__all__ = ["collate_samples", "SynthRoadDataModule", "worker_init"]


def collate_samples(items: Sequence[Mapping]) -> dict:
    """Stack SynthRoad items into a batch, keeping the variable number of GT instances per sample.

    Args:
        items: B dataset items (see :class:`~safemap_geo.data.SynthRoad`), all from one rig.

    Returns:
        ``images`` (B, N, 3, H, W), ``intrinsics`` (B, N, 3, 3), ``ego_T_cam`` (B, N, 4, 4), ``view_mask``
        (B, N) bool (the items' own ``view_mask`` when present, else all True), ``camera_names`` (N names),
        ``gt_pts`` list (B) of lists of (P_k, 2) float32 arrays, ``gt_labels`` list (B) of (K,) int64
        tensors, ``meta`` list (B) of dicts; with sequence items also ``prev_images``, ``prev_T_ego`` and
        ``prev_view_mask`` (:func:`~safemap_geo.data.sequence.collate_sequence`).
    """
    if len(items) == 0:
        raise ValueError("collate_samples: got an empty list of items")
    names = tuple(items[0]["camera_names"])
    for k, it in enumerate(items):
        if tuple(it["camera_names"]) != names:
            raise ValueError(f"collate_samples: item {k} has cameras {tuple(it['camera_names'])}, item 0 has {names}")
        if tuple(it["images"].shape) != tuple(items[0]["images"].shape):
            raise ValueError(
                f"collate_samples: item {k} has images {tuple(it['images'].shape)}, item 0 has {tuple(items[0]['images'].shape)}"
            )
    n = len(names)
    masks = [
        torch.as_tensor(it["view_mask"], dtype=torch.bool) if "view_mask" in it else torch.ones(n, dtype=torch.bool)
        for it in items
    ]
    return {
        "images": torch.stack([it["images"] for it in items]),
        "intrinsics": torch.stack([torch.as_tensor(it["intrinsics"]) for it in items]),
        "ego_T_cam": torch.stack([torch.as_tensor(it["ego_T_cam"]) for it in items]),
        "view_mask": torch.stack(masks),
        "camera_names": names,
        "gt_pts": [[np.asarray(p, dtype=np.float32) for p in it["gt_pts"]] for it in items],
        "gt_labels": [torch.as_tensor(np.asarray(it["gt_labels"]), dtype=torch.int64) for it in items],
        "meta": [dict(it.get("meta", {})) for it in items],
        **collate_sequence(items),  # previous key frames, when the items carry them
    }


def worker_init(_worker_id: int) -> None:
    """DataLoader worker setup: one OpenCV and one torch thread per worker (the workers are the parallelism)."""
    import cv2

    cv2.setNumThreads(1)
    torch.set_num_threads(1)


class SynthRoadDataModule(LightningDataModule):
    """Train / val / test SynthRoad splits with :func:`collate_samples`.

    Args:
        train_size, val_size, test_size: samples per split.
        batch_size: batch size of every loader.
        num_workers: DataLoader workers (0: in the main process).
        seed: dataset seed; also seeds the training shuffle.
        image_size: ``(H, W)`` of the rendered images.
        rig: :class:`CameraRig`, preset name (``nuscenes``, ``argoverse2``) or ``None`` (nuScenes).
        cache_dir: optional on-disk cache (one sub-folder per configuration).
        dataset_kwargs: extra keyword arguments of :class:`SynthRoad` (occluders, texture_strength, ...).
        shuffle: shuffle the training split.
        pin_memory, persistent_workers: DataLoader options.
        sequence: ``{frames, dt, speed}`` of :class:`~safemap_geo.data.sequence.SynthRoadSequence` (items with
            previous key frames); None: single frames.
    """

    def __init__(
        self,
        train_size: int = 2000,
        val_size: int = 200,
        test_size: int = 200,
        batch_size: int = 8,
        num_workers: int = 0,
        seed: int = 0,
        image_size: Sequence[int] = DEFAULT_IMAGE_SIZE,
        rig: CameraRig | str | None = None,
        cache_dir: str | Path | None = None,
        dataset_kwargs: Mapping | None = None,
        shuffle: bool = True,
        pin_memory: bool = False,
        persistent_workers: bool = False,
        sequence: Mapping | None = None,
    ) -> None:
        super().__init__()
        if int(batch_size) < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        if int(num_workers) < 0:
            raise ValueError(f"num_workers must be >= 0, got {num_workers}")
        self.sizes = {"train": int(train_size), "val": int(val_size), "test": int(test_size)}
        self.batch_size = int(batch_size)
        self.num_workers = int(num_workers)
        self.seed = int(seed)
        self.rig = resolve_rig(rig, None if image_size is None else tuple(int(v) for v in image_size))
        self.image_size = tuple(self.rig.image_size)
        self.cache_dir = None if cache_dir in (None, "") else str(cache_dir)
        self.dataset_kwargs = dict(dataset_kwargs or {})
        self.shuffle = bool(shuffle)
        self.pin_memory = bool(pin_memory)
        self.persistent_workers = bool(persistent_workers) and self.num_workers > 0
        self.sequence = None if sequence is None else {str(k): v for k, v in dict(sequence).items()}
        unknown = set(self.sequence or {}) - {"frames", "dt", "speed"}
        if unknown:
            raise ValueError(f"data.sequence: unknown keys {sorted(unknown)}; known: frames, dt, speed")
        self.datasets: dict[str, SynthRoad] = {}

    def dataset(self, split: str) -> SynthRoad:
        """The data set of one split (built on first use)."""
        if split not in self.datasets:
            if split not in self.sizes:
                raise ValueError(f"unknown split {split!r}; valid splits are {list(self.sizes)}")
            cls, extra = (SynthRoad, {}) if self.sequence is None else (SynthRoadSequence, self.sequence)
            self.datasets[split] = cls(
                split, self.sizes[split], seed=self.seed, rig=self.rig, cache_dir=self.cache_dir, **self.dataset_kwargs,
                **extra,
            )
        return self.datasets[split]

    def setup(self, stage: str | None = None) -> None:
        splits = {"fit": ("train", "val"), "validate": ("val",), "test": ("test",), "predict": ("test",)}
        for split in splits.get(stage, ("train", "val", "test")):
            self.dataset(split)

    def _loader(self, split: str, shuffle: bool) -> DataLoader:
        generator = torch.Generator().manual_seed(self.seed) if shuffle else None
        return DataLoader(
            self.dataset(split),
            batch_size=self.batch_size,
            shuffle=shuffle,
            num_workers=self.num_workers,
            collate_fn=collate_samples,
            worker_init_fn=worker_init if self.num_workers > 0 else None,
            generator=generator,
            pin_memory=self.pin_memory,
            persistent_workers=self.persistent_workers,
        )

    def train_dataloader(self) -> DataLoader:
        return self._loader("train", self.shuffle)

    def val_dataloader(self) -> DataLoader:
        return self._loader("val", False)

    def test_dataloader(self) -> DataLoader:
        return self._loader("test", False)

    def predict_dataloader(self) -> DataLoader:
        return self._loader("test", False)
