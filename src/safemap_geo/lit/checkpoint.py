"""Checkpoints: atomic writes, true ``last.ckpt``, ``ckpt_path=last`` resolution and loading with clear
errors.

:class:`AtomicModelCheckpoint` is Lightning's ``ModelCheckpoint`` with two changes:

- **Atomic writes.** Every write (``last.ckpt``, the best checkpoint) goes to a temporary file in the same
  directory that ``utils.io.atomic_replace`` then commits (fsync + ``os.replace``), so an interrupted run
  never leaves a truncated checkpoint behind: a resume always finds either the previous complete checkpoint or
  the new one.
- **``last.ckpt`` is the most recent save point.** Lightning 2.6 writes ``last.ckpt`` only at a step where a
  top-k checkpoint is written (when the monitored metric improves), which makes it a copy of the best one.
  Here ``last.ckpt`` is written after every validation, every ``every_n_train_steps`` optimiser steps, at
  the end of training and when training is stopped by SIGTERM or Ctrl-C; the top-k (``best.ckpt``) is
  decided at every validation from the fresh ``val`` metrics only.

Weights that are not finite are never written: the write raises and the previous files stay as they were.

Reading side (kept below the writer): :func:`find_checkpoint` is the one place that turns a file or a run
directory into a checkpoint file, with an explicit preference order (``safemap-train`` resumes
``prefer=("last",)``, ``safemap-eval`` scores ``prefer=("best", "last")``); :func:`resolve_ckpt_path` adds
the training CLI's ``null`` / ``last`` values; :func:`load_checkpoint` reads with ``weights_only=True``.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import Any
from weakref import proxy

import lightning.pytorch as pl
import torch
from lightning.pytorch.callbacks import ModelCheckpoint
from lightning.pytorch.utilities.exceptions import SIGTERMException

from safemap_geo.utils.io import atomic_replace, load_torch_file

__all__ = [
    "CHECKPOINT_NAMES",
    "AtomicModelCheckpoint",
    "find_checkpoint",
    "load_baseline_weights",
    "load_checkpoint",
    "nonfinite_parameters",
    "resolve_ckpt_path",
]


def _is_local(path: str) -> bool:
    return "://" not in str(path) or str(path).startswith("file://")


def nonfinite_parameters(module: torch.nn.Module) -> list[str]:
    """Names of the parameters and floating-point buffers of ``module`` holding NaN or inf."""
    named = list(module.named_parameters()) + [
        (n, b) for n, b in module.named_buffers() if b.is_floating_point()
    ]
    return [name for name, t in named if not bool(torch.isfinite(t.detach()).all())]


class AtomicModelCheckpoint(ModelCheckpoint):
    """``ModelCheckpoint`` with atomic writes and a ``last.ckpt`` that is always the most recent save point.

    Takes the arguments of :class:`lightning.pytorch.callbacks.ModelCheckpoint`, except that
    ``every_n_train_steps`` sets how often ``last.ckpt`` is written between validations (None or 0: only
    at validations, the end of training and interruptions); the top-k checkpoints (monitored metric) are
    considered at every validation. Remote (fsspec URL) paths fall back to Lightning's ordinary write.
    """

    def __init__(self, *args: Any, every_n_train_steps: int | None = None, **kwargs: Any) -> None:
        n = 0 if every_n_train_steps is None else every_n_train_steps
        if isinstance(n, bool) or not isinstance(n, int) or n < 0:
            raise ValueError(
                f"callbacks.model_checkpoint.every_n_train_steps must be a non-negative integer or "
                f"null, got {every_n_train_steps!r}"
            )
        super().__init__(*args, **kwargs)
        self.last_every_n_train_steps = n
        self._last_step_of_last = -1

    # ------------------------------------------------------------------ when
    def _may_save(self, trainer: pl.Trainer) -> bool:
        from lightning.pytorch.trainer.states import TrainerFn

        return not (
            bool(trainer.fast_dev_run) or trainer.state.fn != TrainerFn.FITTING or trainer.sanity_checking
        )

    def _write_last(self, trainer: pl.Trainer) -> None:
        if not self.save_last or (self._last_step_of_last == trainer.global_step and self.last_model_path):
            return
        self._save_last_checkpoint(trainer, self._monitor_candidates(trainer))
        self._last_step_of_last = trainer.global_step

    def on_train_batch_end(
        self, trainer: pl.Trainer, pl_module: pl.LightningModule, outputs: Any, batch: Any, batch_idx: int
    ) -> None:
        n = self.last_every_n_train_steps
        if n >= 1 and trainer.global_step % n == 0 and trainer.global_step > 0 and self._may_save(trainer):
            self._write_last(trainer)

    def on_validation_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        if not self._may_save(trainer):
            return
        candidates = self._monitor_candidates(trainer)
        self._save_topk_checkpoint(trainer, candidates)
        # rewrite last even when written at this step before the validation: now it holds the best score
        self._last_step_of_last = -1
        self._write_last(trainer)

    def on_train_epoch_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        # runs without validation batches: Lightning's epoch-end top-k, then last at the same point
        if self._may_save(trainer) and self._should_save_on_train_epoch_end(trainer):
            candidates = self._monitor_candidates(trainer)
            if self._every_n_epochs >= 1 and (trainer.current_epoch + 1) % self._every_n_epochs == 0:
                self._save_topk_checkpoint(trainer, candidates)
            self._write_last(trainer)

    def on_train_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        if self._may_save(trainer):
            self._write_last(trainer)

    def on_exception(
        self, trainer: pl.Trainer, pl_module: pl.LightningModule, exception: BaseException
    ) -> None:
        """SIGTERM (Lightning raises it after the current batch) or Ctrl-C: write ``last.ckpt`` now.

        Any other exception writes nothing: the previous save point stays the newest checkpoint.
        """
        if not isinstance(exception, SIGTERMException | KeyboardInterrupt) or not self._may_save(trainer):
            return
        if nonfinite_parameters(pl_module):
            return
        self._write_last(trainer)

    # ------------------------------------------------------------------ how
    def _save_checkpoint(self, trainer: pl.Trainer, filepath: str) -> None:
        bad = nonfinite_parameters(trainer.lightning_module)
        if bad:
            raise FloatingPointError(
                f"refusing to write {os.path.basename(str(filepath))} at step {trainer.global_step}: "
                "non-finite "
                f"weights in {', '.join(bad[:5])}{' ...' if len(bad) > 5 else ''}"
            )
        if not _is_local(filepath):
            super()._save_checkpoint(trainer, filepath)
            return
        filepath = str(filepath).removeprefix("file://")
        tmp = os.path.join(os.path.dirname(filepath) or ".", f".{os.path.basename(filepath)}.tmp")
        # Strategy.save_checkpoint writes on global rank 0 only and ends with a barrier.
        try:
            trainer.save_checkpoint(tmp, self.save_weights_only)
            if trainer.is_global_zero:
                atomic_replace(tmp, filepath)
        except BaseException:
            if trainer.is_global_zero:
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(tmp)
            raise
        trainer.strategy.barrier("AtomicModelCheckpoint._save_checkpoint")
        self._last_global_step_saved = trainer.global_step
        self._last_checkpoint_saved = filepath
        if trainer.is_global_zero:
            for logger in trainer.loggers:
                logger.after_save_checkpoint(proxy(self))


# --- reading side: resolving and loading checkpoints -------------------------------------------------------

#: The checkpoint files a run directory holds, ``checkpoints/<name>.ckpt``: ``best`` (the top-1 checkpoint of
#: the monitored metric) and ``last`` (the latest training state).
CHECKPOINT_NAMES = ("best", "last")


def _check_prefer(prefer: tuple[str, ...] | list[str]) -> tuple[str, ...]:
    prefer = tuple(prefer)
    if not prefer or any(name not in CHECKPOINT_NAMES for name in prefer):
        raise ValueError(f"prefer must be a non-empty sequence of {CHECKPOINT_NAMES}, got {prefer!r}")
    return prefer


def find_checkpoint(
    path: str | os.PathLike, prefer: tuple[str, ...] = ("last",), label: str = "ckpt_path"
) -> Path:
    """The checkpoint file that ``path`` names, trying run-directory checkpoints in the order ``prefer``.

    Args:
        path: a checkpoint file (returned as it is), or a run directory: the first of
            ``<path>/checkpoints/<name>.ckpt`` and ``<path>/<name>.ckpt`` (a ``checkpoints/`` folder itself)
            for ``name`` in ``prefer`` that exists.
        prefer: names from :data:`CHECKPOINT_NAMES`, most wanted first: ``("last",)`` to resume training,
            ``("best", "last")`` to evaluate the best model (``last`` when the run monitored no metric).
        label: the config key ``path`` came from, for the messages.

    Raises:
        ValueError: ``path`` does not exist, or is a directory with none of the preferred checkpoints.
    """
    prefer = _check_prefer(prefer)
    p = Path(path).expanduser()
    if p.is_dir():
        for name in prefer:
            for candidate in (p / "checkpoints" / f"{name}.ckpt", p / f"{name}.ckpt"):
                if candidate.is_file():
                    return candidate
        wanted = " or ".join(f"checkpoints/{name}.ckpt" for name in prefer)
        raise ValueError(f"{label}={path}: directory has no {wanted}")
    if not p.is_file():
        raise ValueError(f"{label}={path}: no such checkpoint file")
    return p


def resolve_ckpt_path(
    ckpt_path: str | os.PathLike | None,
    output_dir: str | os.PathLike,
    must_exist: bool = False,
    prefer: tuple[str, ...] = ("last",),
) -> str | None:
    """Turn the training CLI's ``ckpt_path`` config value into a checkpoint file (or None to start fresh).

    Args:
        ckpt_path: None (fresh run); ``"last"`` (this run directory's ``checkpoints/last.ckpt``, None when it
            does not exist yet, so re-running a command with ``ckpt_path=last`` resumes an interrupted run
            and starts a new one otherwise); a run directory or a checkpoint file (:func:`find_checkpoint`
            with ``prefer``).
        output_dir: the run directory.
        must_exist: raise instead of returning None when ``"last"`` finds no checkpoint.
        prefer: the run-directory preference order (:func:`find_checkpoint`); resuming wants ``("last",)``.

    Raises:
        ValueError: a given path that does not exist, or a directory without the preferred checkpoints.
    """
    if ckpt_path is None or str(ckpt_path).strip() in ("", "null", "None"):
        return None
    if str(ckpt_path) == "last":
        last = Path(output_dir) / "checkpoints" / "last.ckpt"
        if last.is_file():
            return str(last)
        if must_exist:
            raise ValueError(f"ckpt_path=last: no checkpoint at {last}")
        return None
    return str(find_checkpoint(ckpt_path, prefer))


def load_checkpoint(path: str | os.PathLike, label: str = "ckpt_path") -> dict[str, Any]:
    """Load a Lightning checkpoint onto the CPU with ``torch.load(weights_only=True)``.

    A checkpoint is data: tensors, numbers, strings and plain containers (``safemap-train``'s own hold the
    resolved run config as such); nothing in it is executed while it is read (SECURITY.md). The saved run
    config is not acted on here: :mod:`safemap_geo.lit.trusted` vets what may be built from it.

    Raises:
        UnsafeFileError: (a ValueError) the file holds pickled objects that are not plain data.
        ValueError: missing file, unreadable/corrupt file, or a file that is not a Lightning checkpoint.
    """
    ckpt = load_torch_file(path, label=label)
    if not isinstance(ckpt, dict) or "state_dict" not in ckpt:
        raise ValueError(f"{label}={path}: not a Lightning checkpoint (no 'state_dict')")
    return ckpt


def load_baseline_weights(model: torch.nn.Module, ckpt_path: str | os.PathLike) -> dict[str, list[str]]:
    """Initialise ``model`` from a baseline checkpoint file (``model.init_from`` of a fine-tune).

    The file is read as data (``weights_only=True``): a Lightning checkpoint (``{"state_dict": ...}``, the
    network under ``model.``) or a plain state dict; the rules of what must match are
    :func:`~safemap_geo.models.baseline_state.load_baseline_state`'s.

    Raises:
        ValueError: unreadable or unsafe file, or weights that do not fit (see ``load_baseline_state``).
    """
    from safemap_geo.models.baseline_state import load_baseline_state

    path = os.fspath(ckpt_path)
    ckpt = load_torch_file(path, label="init_from")
    state = ckpt.get("state_dict", ckpt) if isinstance(ckpt, dict) else None
    return load_baseline_state(model, state, source=f"init_from={path}")
