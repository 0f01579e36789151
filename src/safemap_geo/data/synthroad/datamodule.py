"""The SynthRoad Lightning data module: train / val / test splits of frames or sequences."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

from lightning.pytorch import LightningDataModule

from safemap_geo.data.batching import SplitLoaders
from safemap_geo.data.synthroad.dataset import DEFAULT_IMAGE_SIZE, SynthRoad, resolve_rig
from safemap_geo.data.synthroad.sequence import SynthRoadSequence
from safemap_geo.geometry import CameraRig

__all__ = ["SynthRoadDataModule"]


class SynthRoadDataModule(SplitLoaders, LightningDataModule):
    """Train / val / test SynthRoad splits with :func:`collate_samples`.

    Args:
        train_size, val_size, test_size: samples per split.
        batch_size: batch size of every loader.
        num_workers: DataLoader workers (0: in the main process).
        seed: dataset seed; also seeds the training shuffle.
        image_size: ``(H, W)`` of the rendered images.
        rig: :class:`CameraRig`, preset name (``nuscenes``, ``argoverse2``) or ``None`` (nuScenes).
        cache_dir: optional on-disk cache (one sub-folder per configuration).
        cache_max_gb: bound on the cache's size in GB (least recently used samples are removed); None:
            unbounded.
        dataset_kwargs: extra keyword arguments of :class:`SynthRoad` (occluders, texture_strength, ...).
        shuffle: shuffle the training split.
        pin_memory, persistent_workers: DataLoader options.
        sequence: ``{frames, dt, speed}`` of :class:`~.sequence.SynthRoadSequence` (items with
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
        cache_max_gb: float | None = None,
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
        if cache_max_gb is not None and not (isinstance(cache_max_gb, int | float) and cache_max_gb > 0):
            raise ValueError(
                f"data.cache_max_gb must be a positive number of GB or null, got {cache_max_gb!r}"
            )
        self.cache_max_gb = cache_max_gb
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
                split,
                self.sizes[split],
                seed=self.seed,
                rig=self.rig,
                cache_dir=self.cache_dir,
                cache_max_gb=self.cache_max_gb,
                **self.dataset_kwargs,
                **extra,
            )
        return self.datasets[split]

    def setup(self, stage: str | None = None) -> None:
        splits = {"fit": ("train", "val"), "validate": ("val",), "test": ("test",), "predict": ("test",)}
        for split in splits.get(stage, ("train", "val", "test")):
            self.dataset(split)
