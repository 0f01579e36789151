"""Experiment tracking: BEV prediction-vs-GT pictures of validation in the loggers that take images.

:class:`BevPictureLogger` (a Lightning callback, ``callbacks.bev_pictures``) draws, after every validation,
the first ``num_samples`` validation samples (:func:`~safemap_geo.viz.bev.bev_comparison_figure`: ground truth
left, predictions above ``score_threshold`` right) and hands each figure to every logger with an
``experiment.add_figure`` (TensorBoard), tagged ``val/bev_<k>`` at the global step. Rank 0 only; loggers
without images (CSV) are skipped.

:class:`ResumableProgressBar` (``callbacks.progress_bar``) is Lightning's TQDM bar, except that a run resumed
part-way into an epoch shows that epoch, its length and the rate since the resume. Lightning skips
``on_train_epoch_start`` on a mid-epoch restart, so the stock bar shows ``Training: n/?`` with a rate counted
as if the restored batches had been run since the start.
"""

from __future__ import annotations

import lightning.pytorch as pl
from lightning.pytorch.callbacks import TQDMProgressBar
from lightning.pytorch.callbacks.progress.tqdm_progress import convert_inf

__all__ = ["BevPictureLogger", "ResumableProgressBar"]


class ResumableProgressBar(TQDMProgressBar):
    """``TQDMProgressBar`` that keeps the epoch, the total and an honest rate after a mid-epoch resume."""

    def on_train_start(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        super().on_train_start(trainer, pl_module)
        if not trainer.fit_loop.restarted_mid_epoch:
            return  # on_train_epoch_start sets the bar up
        done = trainer.fit_loop.epoch_loop.batch_progress.current.processed  # batches run in this epoch
        # what the bar would have shown from the epoch's start (total_train_batches: what is left of this run)
        total = min(trainer.num_training_batches, done + self.total_train_batches)
        bar = self.train_progress_bar
        bar.reset(total=convert_inf(total))
        bar.initial = bar.n = done
        bar.set_description(f"Epoch {trainer.current_epoch}")


class BevPictureLogger(pl.Callback):
    """Log BEV prediction pictures of validation to image-capable loggers (module docstring).

    Args:
        num_samples: pictures per validation (the first validation samples, in dataset order).
        score_threshold: predictions drawn from this confidence up.
    """

    def __init__(self, num_samples: int = 2, score_threshold: float = 0.3) -> None:
        if int(num_samples) < 0:
            raise ValueError(f"BevPictureLogger: num_samples must be >= 0, got {num_samples}")
        self.num_samples, self.score_threshold = int(num_samples), float(score_threshold)

    def on_validation_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        samples = getattr(pl_module, "val_samples", None) or []
        targets = [
            lg.experiment for lg in trainer.loggers if hasattr(getattr(lg, "experiment", None), "add_figure")
        ]
        if (
            not trainer.is_global_zero
            or trainer.sanity_checking
            or not samples
            or not targets
            or not self.num_samples
        ):
            return
        from safemap_geo.viz.bev import bev_comparison_figure

        grid = pl_module.grid
        window = (grid.x_range, grid.y_range)
        for k, rec in enumerate(samples[: self.num_samples]):
            fig = bev_comparison_figure(
                rec["gt"],
                rec["pred"],
                window,
                self.score_threshold,
                f"step {trainer.global_step}, sample {rec['key']}",
            )
            for exp in targets:
                exp.add_figure(f"val/bev_{k}", fig, global_step=trainer.global_step, close=False)
