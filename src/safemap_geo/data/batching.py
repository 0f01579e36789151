"""Batching shared by every data source: collation, a resumable training loader and the split loaders of a
data module.

The training loader is resumable: its order is a pure function of ``(seed, epoch)`` and its ``state_dict``
(which Lightning stores in every checkpoint under ``loops.fit_loop.state_dict.combined_loader``) holds the
epoch and the number of batches already yielded, so a run resumed from a mid-epoch checkpoint sees exactly
the batches the uninterrupted run would have seen next.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader, DistributedSampler

__all__ = [
    "ResumableDataLoader",
    "ResumableSampler",
    "SplitLoaders",
    "collate_depth",
    "collate_samples",
    "collate_sequence",
    "worker_init",
]


def collate_samples(items: Sequence[Mapping]) -> dict:
    """Stack SynthRoad items into a batch, keeping the variable number of GT instances per sample.

    Args:
        items: B dataset items (see :class:`~safemap_geo.data.SynthRoad`), all from one rig.

    Returns:
        ``images`` (B, N, 3, H, W), ``intrinsics`` (B, N, 3, 3), ``ego_T_cam`` (B, N, 4, 4), ``view_mask``
        (B, N) bool (the items' own ``view_mask`` when present, else all True), ``camera_names`` (N names),
        ``gt_pts`` list (B) of lists of (P_k, 2) float32 arrays, ``gt_labels`` list (B) of (K,) int64
        tensors, ``meta`` list (B) of dicts; ``depth`` (B, N, h_d, w_d) when the items carry depth targets;
        with sequence items also ``prev_images``, ``prev_T_ego`` and
        ``prev_view_mask`` (:func:`collate_sequence`).
    """
    if len(items) == 0:
        raise ValueError("collate_samples: got an empty list of items")
    names = tuple(items[0]["camera_names"])
    for k, it in enumerate(items):
        if tuple(it["camera_names"]) != names:
            raise ValueError(
                f"collate_samples: item {k} has cameras {tuple(it['camera_names'])}, item 0 has {names}"
            )
        if tuple(it["images"].shape) != tuple(items[0]["images"].shape):
            raise ValueError(
                f"collate_samples: item {k} has images {tuple(it['images'].shape)}, item 0 has "
                f"{tuple(items[0]['images'].shape)}"
            )
    n = len(names)
    masks = [
        torch.as_tensor(it["view_mask"], dtype=torch.bool)
        if "view_mask" in it
        else torch.ones(n, dtype=torch.bool)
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
        **collate_depth(items),
        **collate_sequence(items),  # previous key frames, when the items carry them
    }


def collate_depth(items: Sequence[Mapping]) -> dict:
    """``{"depth": (B, N, h_d, w_d)}`` when the items carry depth targets, else ``{}``.

    Raises:
        ValueError: some items have depth and others not, or their shapes differ.
    """
    has = ["depth" in it for it in items]
    if not any(has):
        return {}
    if not all(has):
        raise ValueError("collate_samples: some items carry depth targets and others do not")
    depths = [torch.as_tensor(it["depth"]) for it in items]
    shape = tuple(depths[0].shape)
    for k, d in enumerate(depths):
        if d.ndim != 3 or tuple(d.shape) != shape:
            raise ValueError(f"collate_samples: item {k} has depth {tuple(d.shape)}, item 0 has {shape}")
    return {"depth": torch.stack(depths)}


def collate_sequence(items: Sequence[Mapping]) -> dict:
    """The sequence part of a batch: ``prev_images`` (B, T, N, 3, H, W), ``prev_T_ego`` (B, T, 4, 4) and
    ``prev_view_mask`` (B, T, N) bool (the items' own, else all True); ``{}`` when the items have no frames.

    Raises:
        ValueError: some items have previous frames and others not, or their shapes differ.
    """
    has = ["prev_images" in it for it in items]
    if not any(has):
        return {}
    if not all(has):
        raise ValueError("collate_samples: some items carry previous frames (prev_images) and others do not")
    shape = tuple(items[0]["prev_images"].shape)
    for k, it in enumerate(items):
        if tuple(it["prev_images"].shape) != shape:
            raise ValueError(
                f"collate_samples: item {k} has prev_images {tuple(it['prev_images'].shape)}, item 0 "
                f"has {shape}"
            )
    t, n = shape[:2]
    masks = [
        torch.as_tensor(it["prev_view_mask"], dtype=torch.bool)
        if "prev_view_mask" in it
        else torch.ones(t, n, dtype=torch.bool)
        for it in items
    ]
    return {
        "prev_images": torch.stack([it["prev_images"] for it in items]),
        "prev_T_ego": torch.stack([torch.as_tensor(it["prev_T_ego"]) for it in items]),
        "prev_view_mask": torch.stack(masks),
    }


def worker_init(_worker_id: int) -> None:
    """DataLoader worker setup: one OpenCV and one torch thread per worker (the workers are the
    parallelism)."""
    import cv2

    cv2.setNumThreads(1)
    torch.set_num_threads(1)


def _dist_world() -> tuple[int, int]:
    """``(num_replicas, rank)`` of the initialised torch.distributed group, else ``(1, 0)``."""
    if torch.distributed.is_available() and torch.distributed.is_initialized():
        return torch.distributed.get_world_size(), torch.distributed.get_rank()
    return 1, 0


class ResumableSampler(DistributedSampler):
    """Epoch-seeded sampler (shuffled or in order) that can start part-way into an epoch.

    The order of epoch ``e`` is torch's ``DistributedSampler`` order (a permutation drawn from
    ``seed + e``, this rank's share of it); one process is the one-replica case. Because it is a
    ``DistributedSampler``, Lightning keeps it under DDP instead of wrapping it.

    Args:
        dataset: the (sized) data set.
        shuffle: permute every epoch (else in index order).
        seed: seed of the permutations.
    """

    def __init__(self, dataset: Any, shuffle: bool = True, seed: int = 0) -> None:
        replicas, rank = _dist_world()
        super().__init__(
            dataset, num_replicas=replicas, rank=rank, shuffle=shuffle, seed=int(seed), drop_last=False
        )
        self.start = 0
        self.iter_epoch = 0

    def skip(self, epoch: int, samples: int) -> None:
        """Make the next iteration the rest of epoch ``epoch`` after its first ``samples`` indices."""
        if not 0 <= int(samples) <= self.num_samples:
            raise ValueError(
                f"ResumableSampler: cannot skip {samples} of an epoch of {self.num_samples} samples"
            )
        self.set_epoch(int(epoch))
        self.start = int(samples)

    def __iter__(self) -> Iterator[int]:
        start, self.start = self.start, 0
        self.iter_epoch = self.epoch  # the epoch this iteration draws (set_epoch may come after iter(loader))
        return iter(list(super().__iter__())[start:])


class ResumableDataLoader(DataLoader):
    """``DataLoader`` over a :class:`ResumableSampler` with Lightning's ``state_dict`` / ``load_state_dict``.

    The state counts the batches handed out in the current epoch (the loader yields batches in order for any
    ``num_workers``, and Lightning does not prefetch from a sized loader), so a checkpoint written after
    batch ``i`` resumes with batch ``i + 1``. A state whose epoch was used up starts the next epoch.
    """

    def __init__(self, dataset: Any, *, sampler: ResumableSampler, batch_size: int, **kwargs: Any) -> None:
        if not isinstance(sampler, ResumableSampler):
            raise ValueError(f"ResumableDataLoader needs a ResumableSampler, got {type(sampler).__name__}")
        super().__init__(
            dataset, sampler=sampler, batch_size=batch_size, shuffle=False, drop_last=False, **kwargs
        )
        self._yielded = 0

    def __iter__(self) -> Iterator[Any]:
        sampler = self.sampler
        assert isinstance(sampler, ResumableSampler) and self.batch_size is not None
        self._yielded = sampler.start // self.batch_size
        return self._count(super().__iter__())

    def _count(self, batches: Iterator[Any]) -> Iterator[Any]:
        for batch in batches:
            self._yielded += 1
            yield batch

    def state_dict(self) -> dict[str, Any]:
        sampler = self.sampler
        assert isinstance(sampler, ResumableSampler)
        return {
            "epoch": sampler.iter_epoch,
            "batches": self._yielded,
            "batch_size": self.batch_size,
            "num_samples": sampler.num_samples,
            "seed": sampler.seed,
            "shuffle": sampler.shuffle,
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        sampler = self.sampler
        assert isinstance(sampler, ResumableSampler) and self.batch_size is not None
        saved = {k: state.get(k) for k in ("batch_size", "num_samples", "seed", "shuffle")}
        current = {
            "batch_size": self.batch_size,
            "num_samples": sampler.num_samples,
            "seed": sampler.seed,
            "shuffle": sampler.shuffle,
        }
        if saved != current:
            differ = {k: (saved[k], current[k]) for k in saved if saved[k] != current[k]}
            raise ValueError(
                f"resume: the training data loader differs from the checkpoint's ({differ}: "
                "(checkpoint, now)); resume only the same run"
            )
        epoch, done = int(state["epoch"]), int(state["batches"]) * self.batch_size
        if done >= sampler.num_samples:
            epoch, done = epoch + 1, 0
        sampler.skip(epoch, done)


class SplitLoaders:
    """The data loaders of a data module that has ``dataset(split)`` and the attributes ``batch_size``,
    ``num_workers``, ``seed``, ``shuffle``, ``pin_memory`` and ``persistent_workers``: a resumable, seeded
    training loader (:class:`ResumableDataLoader`) and ordered val / test / predict loaders."""

    def _loader_kwargs(self) -> dict[str, Any]:
        # a generator of its own: the loader's worker base seed never draws from (or moves) torch's global RNG
        return {
            "batch_size": self.batch_size,
            "num_workers": self.num_workers,
            "collate_fn": collate_samples,
            "worker_init_fn": worker_init if self.num_workers > 0 else None,
            "generator": torch.Generator().manual_seed(self.seed),
            "pin_memory": self.pin_memory,
            "persistent_workers": self.persistent_workers,
        }

    def _loader(self, split: str, shuffle: bool) -> DataLoader:
        return DataLoader(self.dataset(split), shuffle=shuffle, **self._loader_kwargs())

    def train_dataloader(self) -> ResumableDataLoader:
        """The training loader: resumable mid-epoch (see :class:`ResumableDataLoader`)."""
        data = self.dataset("train")
        kwargs = self._loader_kwargs()
        sampler = ResumableSampler(data, shuffle=self.shuffle, seed=self.seed)
        return ResumableDataLoader(data, sampler=sampler, **kwargs)

    def val_dataloader(self) -> DataLoader:
        return self._loader("val", False)

    def test_dataloader(self) -> DataLoader:
        return self._loader("test", False)

    def predict_dataloader(self) -> DataLoader:
        return self._loader("test", False)
