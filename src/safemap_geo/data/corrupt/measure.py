"""How strongly a corruption changed an image: the statistics the corruption parity is measured with."""

from __future__ import annotations

import numpy as np
import torch

__all__ = ["strength"]


def strength(clean: np.ndarray | torch.Tensor, corrupted: np.ndarray | torch.Tensor) -> dict[str, float]:
    """How strongly an image was changed: the statistics the corruption parity is measured with.

    Args:
        clean, corrupted: one view (H, W, 3) numpy or (3, H, W) tensor, float in [0, 1], the same shape.

    Returns:
        ``ssim`` (SSIM of the grey images, 11-px Gaussian window), ``mean_shift`` (mean(corrupted) -
        mean(clean)) and ``hf_energy`` (mean squared difference between the grey image and its Gaussian blur
        of sigma 1 px, of the corrupted image, relative to the clean one's).
    """
    import kornia

    def grey(x):
        t = torch.as_tensor(np.asarray(x) if not isinstance(x, torch.Tensor) else x, dtype=torch.float64)
        if t.ndim != 3 or 3 not in (t.shape[0], t.shape[-1]):
            raise ValueError(f"strength: images must be (H, W, 3) or (3, H, W), got {tuple(t.shape)}")
        t = t.permute(2, 0, 1) if t.shape[-1] == 3 and t.shape[0] != 3 else t
        return t.mean(dim=0, keepdim=True)[None]

    a, b = grey(clean), grey(corrupted)
    if a.shape != b.shape:
        raise ValueError(f"strength: clean {tuple(a.shape)} and corrupted {tuple(b.shape)} differ in shape")

    def hf(t):
        return float(
            ((t - kornia.filters.gaussian_blur2d(t, (7, 7), (1.0, 1.0), border_type="replicate")) ** 2).mean()
        )

    return {
        "ssim": float(kornia.metrics.ssim(a, b, 11).mean()),
        "mean_shift": float(b.mean() - a.mean()),
        "hf_energy": hf(b) / max(hf(a), 1e-12),
    }
