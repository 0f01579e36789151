"""Random view masking for training with incomplete observations (SafeMap's augmentation).

Per sample, with probability ``prob``, ``k`` distinct views chosen uniformly at random are marked missing
(False) in the ``view_mask`` (B, N) bool (True = available); the images stay complete, the model zeroes
missing views itself (docs/ARCHITECTURE.md) and SafeMap uses the complete images for its no-grad teacher.

The draw of a sample is a pure function of ``(seed, epoch, sample key)``: independent of the batch it lands
in, of the data-loader workers and of the DDP rank, so a run and its resume mask the same views.

With sequences (batches with ``prev_images``), ``persistent`` (default) keeps a sample's missing views
missing in its previous frames too (:func:`previous_inputs`): a camera that fails stays failed.
"""

from __future__ import annotations

from collections.abc import Hashable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import torch

from safemap_geo.models.temporal import TemporalInputs
from safemap_geo.utils.seeding import make_generator

__all__ = ["PREVIOUS_FRAME_MODES", "ViewMasking", "ablate_previous", "previous_inputs", "sample_view_mask"]

# what an evaluation gives a temporal model as its previous frames (``eval.previous_frame``)
PREVIOUS_FRAME_MODES = ("keep", "blank", "shuffle")


def sample_view_mask(num_views: int, k: int, generator: torch.Generator) -> torch.Tensor:
    """A view mask (num_views,) bool with exactly ``k`` random views False.

    Args:
        num_views: N >= 1.
        k: number of missing views, 0 <= k < N (at least one view stays).
        generator: CPU generator that makes the draw.
    """
    if num_views < 1:
        raise ValueError(f"num_views must be >= 1, got {num_views}")
    if not 0 <= k < num_views:
        raise ValueError(f"k (missing views) must lie in [0, {num_views - 1}] for {num_views} views, got {k}")
    mask = torch.ones(num_views, dtype=torch.bool)
    if k:
        mask[torch.randperm(num_views, generator=generator)[:k]] = False
    return mask


@dataclass(frozen=True)
class ViewMasking:
    """Per-sample random view dropping.

    Attributes:
        prob: probability in [0, 1] that a sample loses views (0 disables masking).
        k: views dropped from a masked sample (default 1).
        seed: base seed of the draws.
        persistent: the views dropped from a sample stay dropped in its previous frames (sequences).
    """

    prob: float = 0.0
    k: int = 1
    seed: int = 0
    persistent: bool = True

    def __post_init__(self) -> None:
        prob = float(self.prob)
        if not 0.0 <= prob <= 1.0:
            raise ValueError(f"view_masking.prob must lie in [0, 1], got {self.prob}")
        if isinstance(self.k, bool) or int(self.k) != self.k or int(self.k) < 1:
            raise ValueError(f"view_masking.k must be a positive integer, got {self.k!r}")
        object.__setattr__(self, "prob", prob)
        object.__setattr__(self, "k", int(self.k))

    @property
    def enabled(self) -> bool:
        return self.prob > 0.0

    def sample(self, num_views: int, epoch: int, key: Hashable) -> torch.Tensor:
        """The mask (num_views,) bool of one sample identified by ``key`` in epoch ``epoch``."""
        if not self.enabled:
            return torch.ones(num_views, dtype=torch.bool)
        if self.k >= num_views:
            raise ValueError(f"view_masking.k={self.k} leaves no view of {num_views}; use k < {num_views}")
        g = make_generator(self.seed, "view_masking", int(epoch), key)
        if self.prob < 1.0 and float(torch.rand((), generator=g)) >= self.prob:
            return torch.ones(num_views, dtype=torch.bool)
        return sample_view_mask(num_views, self.k, g)

    def __call__(
        self, num_views: int, epoch: int, keys: Sequence[Hashable], device: torch.device | str | None = None
    ) -> torch.Tensor:
        """Masks (B, num_views) bool for the samples ``keys`` (B,) of a batch, on ``device``."""
        masks = [self.sample(num_views, epoch, key) for key in keys]
        if not masks:
            return torch.ones(0, num_views, dtype=torch.bool, device=device)
        return torch.stack(masks).to(device)


def previous_inputs(
    batch: Mapping[str, Any], view_mask: torch.Tensor, persistent: bool
) -> TemporalInputs | None:
    """The previous frames of a sequence batch as model inputs, or None for a batch of single frames.

    Args:
        batch: a collated batch; sequences carry ``prev_images`` (B, T, N, 3, H, W), ``prev_T_ego`` (B, T, 4,
            4) and optionally ``prev_view_mask`` (B, T, N).
        view_mask: (B, N) bool, the current frame's mask.
        persistent: the current frame's missing views are missing in every previous frame too.

    Returns:
        :class:`~safemap_geo.models.temporal.TemporalInputs` on ``view_mask``'s device, missing views zeroed.
    """
    if "prev_images" not in batch:
        return None
    device = view_mask.device
    images = torch.as_tensor(batch["prev_images"]).to(device)
    b, t, n = images.shape[:3]
    if tuple(view_mask.shape) != (b, n):
        raise ValueError(f"previous_inputs: view_mask must be ({b}, {n}), got {tuple(view_mask.shape)}")
    mask = batch.get("prev_view_mask")
    mask = (
        torch.ones(b, t, n, dtype=torch.bool, device=device)
        if mask is None
        else torch.as_tensor(mask, dtype=torch.bool).to(device)
    )
    if persistent:
        mask = mask & view_mask[:, None, :]
    images = images * mask[..., None, None, None].to(images.dtype)
    pose = torch.as_tensor(batch["prev_T_ego"]).to(device=device, dtype=images.dtype)
    return TemporalInputs(images, mask, pose)


def ablate_previous(batch: Mapping[str, Any], mode: str) -> Mapping[str, Any]:
    """The batch with its previous frames replaced, to measure what a temporal model takes from them.

    Args:
        batch: a collated sequence batch (``prev_images`` (B, T, N, 3, H, W), optionally ``prev_view_mask``).
        mode: ``keep`` (the batch itself); ``blank`` (every view of every previous frame missing: zero
            images, masks False); ``shuffle`` (sample ``i`` gets the previous images and view masks of sample
            ``i - 1`` of the batch, cyclically: another scene's content under its own ``prev_T_ego``, so the
            rig geometry is right and what it shows is wrong).

    Raises:
        ValueError: an unknown mode, a mode other than ``keep`` on a batch without previous frames, or
            ``shuffle`` on a batch of one sample.
    """
    if mode not in PREVIOUS_FRAME_MODES:
        raise ValueError(f"eval.previous_frame must be one of {list(PREVIOUS_FRAME_MODES)}, got {mode!r}")
    if mode == "keep":
        return batch
    if "prev_images" not in batch:
        raise ValueError(
            f"eval.previous_frame={mode} needs sequence data with previous frames (data.sequence), and this "
            "batch has none"
        )
    images = torch.as_tensor(batch["prev_images"])
    b, t, n = images.shape[:3]
    mask = batch.get("prev_view_mask")
    mask = torch.ones(b, t, n, dtype=torch.bool) if mask is None else torch.as_tensor(mask, dtype=torch.bool)
    if mode == "blank":
        return {**batch, "prev_images": torch.zeros_like(images), "prev_view_mask": torch.zeros_like(mask)}
    if b < 2:
        raise ValueError("eval.previous_frame=shuffle needs batches of at least 2 samples (data.batch_size)")
    return {
        **batch,
        "prev_images": torch.roll(images, 1, dims=0),
        "prev_view_mask": torch.roll(mask, 1, dims=0),
    }
