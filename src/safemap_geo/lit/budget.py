"""Time estimate of a run from its first steps: say early when a run will outlast its budget.

A wall-clock limit that stops a run changes what it computes on a slower machine; this callback never stops
anything. After ``warmup_steps`` training steps it measures the seconds per step (from step
``warmup_steps // 2``, past the first slow steps) and logs the estimated time of the rest of the run, and of
``later_steps`` more steps at the same rate (e.g. the later stages of a demo, in steps of this run's cost).
With a ``budget_s`` it warns when the estimate exceeds the budget.
"""

from __future__ import annotations

import time
from typing import Any

import lightning.pytorch as pl

from safemap_geo.utils.logging import get_logger

__all__ = ["StepTimeEstimate", "estimate_seconds"]

log = get_logger(__name__)


def estimate_seconds(seconds_per_step: float, remaining_steps: int, later_steps: float = 0.0) -> float:
    """Seconds for ``remaining_steps`` of this run plus ``later_steps`` more, at ``seconds_per_step``."""
    if not seconds_per_step >= 0.0:
        raise ValueError(f"seconds_per_step must be >= 0, got {seconds_per_step}")
    if remaining_steps < 0 or not later_steps >= 0.0:
        raise ValueError(
            f"remaining_steps and later_steps must be >= 0, got {remaining_steps}, {later_steps}"
        )
    return seconds_per_step * (remaining_steps + later_steps)


class StepTimeEstimate(pl.Callback):
    """Log the estimated remaining time after the first steps; warn when it exceeds ``budget_s``.

    Args:
        warmup_steps: steps before the estimate (the rate is measured over the second half of them).
        budget_s: seconds the rest of the run (plus ``later_steps``) should take; None: no warning.
        later_steps: more steps, in units of this run's steps, that follow this run (0: this run only).
        label: what the estimate is of, in the message (e.g. ``the demo``).
    """

    def __init__(
        self,
        warmup_steps: int = 20,
        budget_s: float | None = None,
        later_steps: float = 0.0,
        label: str = "this run",
    ) -> None:
        super().__init__()
        if int(warmup_steps) < 2:
            raise ValueError(f"warmup_steps must be >= 2, got {warmup_steps}")
        if budget_s is not None and not float(budget_s) > 0:
            raise ValueError(f"budget_s must be positive or null, got {budget_s}")
        if not float(later_steps) >= 0:
            raise ValueError(f"later_steps must be >= 0, got {later_steps}")
        self.warmup_steps = int(warmup_steps)
        self.budget_s = None if budget_s is None else float(budget_s)
        self.later_steps = float(later_steps)
        self.label = str(label)
        self._start: tuple[int, float] | None = None
        self.estimate_s: float | None = None
        self.seconds_per_step: float | None = None

    def on_train_batch_end(
        self, trainer: pl.Trainer, pl_module: pl.LightningModule, outputs: Any, batch: Any, batch_idx: int
    ) -> None:
        step = int(trainer.global_step)
        if self.estimate_s is not None or step < self.warmup_steps // 2:
            return
        now = time.perf_counter()
        if self._start is None:
            self._start = (step, now)
            return
        first, t0 = self._start
        if step - first < self.warmup_steps - self.warmup_steps // 2:
            return
        self.seconds_per_step = (now - t0) / (step - first)
        max_steps = int(trainer.max_steps) if trainer.max_steps and trainer.max_steps > 0 else step
        remaining = max(max_steps - step, 0)
        self.estimate_s = estimate_seconds(self.seconds_per_step, remaining, self.later_steps)
        own = self.seconds_per_step * remaining
        msg = (
            f"step {step}: {self.seconds_per_step:.2f} s/step; the remaining {remaining} steps take about "
            f"{own / 60:.1f} min (validation not included)"
        )
        if self.later_steps:
            msg += f"; {self.label} about {self.estimate_s / 60:.1f} min more"
        if self.budget_s is not None and self.estimate_s > self.budget_s:
            log.warning(
                "%s: more than the %.1f min budget of %s. The run is not cut short (its result does not "
                "depend on the machine's speed); it only ends later.",
                msg,
                self.budget_s / 60,
                self.label,
            )
        else:
            log.info("%s", msg)
