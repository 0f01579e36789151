"""Learning-rate schedules, per optimiser step: linear warmup then cosine decay (MapTR's recipe).

``warmup_cosine`` is written to be used as a Hydra partial (``_partial_: true``): the LightningModule calls
it with the optimiser and the run's total number of steps. The multiplier is a small picklable object (not
a lambda), so ``LambdaLR.state_dict()`` saves it and a resumed run continues the same curve.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

__all__ = ["WarmupCosine", "warmup_cosine"]


@dataclass
class WarmupCosine:
    """Multiplier of the base learning rate at optimiser step ``step`` (0-based).

    ``step < warmup_steps``: linear from ``warmup_ratio`` to 1; then cosine from 1 to ``min_lr_ratio`` at
    ``total_steps``; constant ``min_lr_ratio`` afterwards.
    """

    warmup_steps: int
    total_steps: int
    warmup_ratio: float = 1.0 / 3.0
    min_lr_ratio: float = 1e-3

    def __post_init__(self) -> None:
        if self.warmup_steps < 0:
            raise ValueError(f"scheduler.warmup_steps must be >= 0, got {self.warmup_steps}")
        if self.total_steps < 1:
            raise ValueError(f"scheduler.total_steps must be >= 1, got {self.total_steps}")
        for name in ("warmup_ratio", "min_lr_ratio"):
            v = getattr(self, name)
            if not (0.0 <= v <= 1.0):
                raise ValueError(f"scheduler.{name} must lie in [0, 1], got {v}")

    def __call__(self, step: int) -> float:
        warmup = min(self.warmup_steps, self.total_steps)
        if step < warmup:
            return self.warmup_ratio + (1.0 - self.warmup_ratio) * step / warmup
        span = max(self.total_steps - warmup, 1)
        t = min(max(step - warmup, 0) / span, 1.0)
        return self.min_lr_ratio + (1.0 - self.min_lr_ratio) * 0.5 * (1.0 + math.cos(math.pi * t))


def warmup_cosine(
    optimizer: torch.optim.Optimizer,
    total_steps: int,
    warmup_steps: int = 500,
    warmup_ratio: float = 1.0 / 3.0,
    min_lr_ratio: float = 1e-3,
) -> torch.optim.lr_scheduler.LambdaLR:
    """A ``LambdaLR`` with a :class:`WarmupCosine` multiplier for every parameter group.

    Args:
        optimizer: the optimiser.
        total_steps: optimiser steps of the whole run (``trainer.estimated_stepping_batches``).
        warmup_steps: linear warmup length; clipped to ``total_steps``.
        warmup_ratio: multiplier at step 0.
        min_lr_ratio: multiplier at the end of the cosine.
    """
    return torch.optim.lr_scheduler.LambdaLR(
        optimizer, WarmupCosine(int(warmup_steps), int(total_steps), float(warmup_ratio), float(min_lr_ratio))
    )
