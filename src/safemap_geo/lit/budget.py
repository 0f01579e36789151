"""Time estimate of a run from its first steps: say early when a run will outlast its budget.

A wall-clock limit that stops a run changes what it computes on a slower machine; this callback never stops
anything. After ``warmup_steps`` training steps it measures the seconds per step (from step
``warmup_steps // 2``, past the first slow steps) and logs the estimated time of the rest of the run, and of
``later_steps`` more steps at the same rate (e.g. the later stages of a demo, in steps of this run's cost).
With a ``budget_s`` it warns when the estimate exceeds the budget.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import lightning.pytorch as pl

from safemap_geo.utils.io import atomic_write_json
from safemap_geo.utils.logging import get_logger

__all__ = ["StepCost", "StepTimeEstimate", "estimate_seconds"]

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


class StepCost(pl.Callback):
    """The CPU-seconds (all threads of the process) and wall seconds of the training steps, written to
    ``<run dir>/<filename>`` at every validation and at the end of training.

    A step is timed from ``on_train_batch_start`` to ``on_train_batch_end`` (forward, loss, backward and the
    optimiser step; data loading in the main process and validation are outside); the first ``skip_steps``
    are not counted (allocator and kernel warm-up). The totals are part of the callback's checkpoint state,
    so a resumed run keeps counting. The JSON: ``{steps, cpu_s, wall_s, cpu_s_per_step, wall_s_per_step,
    global_step}``.
    """

    def __init__(self, filename: str = "step_cost.json", skip_steps: int = 10) -> None:
        super().__init__()
        if int(skip_steps) < 0:
            raise ValueError(f"skip_steps must be >= 0, got {skip_steps}")
        self.filename, self.skip_steps = str(filename), int(skip_steps)
        self.steps, self.cpu_s, self.wall_s = 0, 0.0, 0.0
        self._t0: tuple[float, float] | None = None

    def on_train_batch_start(self, trainer: pl.Trainer, pl_module: Any, batch: Any, batch_idx: int) -> None:
        self._t0 = (
            (time.process_time(), time.perf_counter()) if trainer.global_step >= self.skip_steps else None
        )

    def on_train_batch_end(
        self, trainer: pl.Trainer, pl_module: Any, outputs: Any, batch: Any, batch_idx: int
    ) -> None:
        if self._t0 is None:
            return
        self.cpu_s += time.process_time() - self._t0[0]
        self.wall_s += time.perf_counter() - self._t0[1]
        self.steps += 1
        self._t0 = None

    def summary(self, global_step: int) -> dict[str, float]:
        per = max(self.steps, 1)
        return {
            "steps": self.steps,
            "cpu_s": self.cpu_s,
            "wall_s": self.wall_s,
            "cpu_s_per_step": self.cpu_s / per,
            "wall_s_per_step": self.wall_s / per,
            "global_step": int(global_step),
        }

    def _write(self, trainer: pl.Trainer) -> None:
        if trainer.is_global_zero and not trainer.sanity_checking:
            out = Path(trainer.default_root_dir) / self.filename
            atomic_write_json(out, self.summary(trainer.global_step))

    def on_validation_end(self, trainer: pl.Trainer, pl_module: Any) -> None:
        self._write(trainer)

    def on_train_end(self, trainer: pl.Trainer, pl_module: Any) -> None:
        self._write(trainer)

    def state_dict(self) -> dict[str, Any]:
        return {"steps": self.steps, "cpu_s": self.cpu_s, "wall_s": self.wall_s}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.steps = int(state_dict["steps"])
        self.cpu_s, self.wall_s = float(state_dict["cpu_s"]), float(state_dict["wall_s"])
