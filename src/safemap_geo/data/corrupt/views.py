"""View masks: missing views blacked out, and ``k`` views missing drawn uniformly (seeded)."""

from __future__ import annotations

import numpy as np
import torch

from safemap_geo.utils.seeding import check_seed

__all__ = ["check_images", "drop_views", "random_view_mask"]


def check_images(images: torch.Tensor) -> None:
    """ValueError unless ``images`` is a finite float tensor (N, 3, H, W) or (B, N, 3, H, W)."""
    if not isinstance(images, torch.Tensor):
        raise ValueError(f"images must be a torch.Tensor, got {type(images).__name__}")
    if images.ndim not in (4, 5) or images.shape[-3] != 3:
        raise ValueError(f"images must have shape (N, 3, H, W) or (B, N, 3, H, W), got {tuple(images.shape)}")
    if not images.is_floating_point():
        raise ValueError(f"images must be a floating-point tensor in [0, 1], got {images.dtype}")
    if not torch.isfinite(images).all():
        raise ValueError("images contain NaN or inf")


def drop_views(images: torch.Tensor, view_mask: torch.Tensor) -> torch.Tensor:
    """Black out the views marked False (missing); returns a new tensor.

    Args:
        images: (N, 3, H, W) or (B, N, 3, H, W).
        view_mask: bool (N,) or (B, N) (a (N,) mask applies to every sample of a batch); True = available.
    """
    check_images(images)
    mask = torch.as_tensor(view_mask, device=images.device)
    if mask.dtype != torch.bool:
        raise ValueError(f"view_mask must be a bool tensor, got {mask.dtype}")
    lead = tuple(images.shape[:-3])
    if tuple(mask.shape) != lead and not (images.ndim == 5 and tuple(mask.shape) == lead[1:]):
        raise ValueError(
            f"view_mask must have shape {lead} for images {tuple(images.shape)}, got {tuple(mask.shape)}"
        )
    return images * mask.to(images.dtype)[..., None, None, None]


def random_view_mask(
    num_views: int, k: int, generator: np.random.Generator | torch.Generator | int | None = None
) -> torch.Tensor:
    """A view mask (N,) bool with exactly ``k`` views missing (False), chosen uniformly.

    Args:
        num_views: N >= 1.
        k: number of missing views, 0 <= k <= N.
        generator: a numpy ``Generator``, a ``torch.Generator``, an int seed, or None (seed 0).
    """
    if int(num_views) < 1:
        raise ValueError(f"num_views must be >= 1, got {num_views}")
    if not 0 <= int(k) <= int(num_views):
        raise ValueError(f"k must be in [0, {num_views}], got {k}")
    n, k = int(num_views), int(k)
    if isinstance(generator, torch.Generator):
        drop = torch.randperm(n, generator=generator)[:k]
    else:
        if generator is None or isinstance(generator, int | np.integer):
            generator = np.random.default_rng(check_seed(0 if generator is None else generator))
        if not isinstance(generator, np.random.Generator):
            raise ValueError(
                f"generator must be a numpy Generator, torch.Generator or int, got {type(generator).__name__}"
            )
        drop = torch.as_tensor(generator.permutation(n)[:k], dtype=torch.long)
    mask = torch.ones(n, dtype=torch.bool)
    mask[drop] = False
    return mask
