"""Checkpoints: atomic writes, one resolver of ``ckpt_path`` values and safe loading with clear errors.

:class:`AtomicModelCheckpoint` is Lightning's ``ModelCheckpoint`` whose every write (``last.ckpt``, the best
checkpoint, periodic ones) goes to a temporary file in the same directory that is then ``os.replace``d over
the destination, so an interrupted run never leaves a truncated ``last.ckpt`` behind: a resume always finds
either the previous complete checkpoint or the new one.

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
from lightning.pytorch.callbacks import ModelCheckpoint

from safemap_geo.utils.io import load_torch_file

__all__ = [
    "CHECKPOINT_NAMES",
    "AtomicModelCheckpoint",
    "find_checkpoint",
    "load_checkpoint",
    "resolve_ckpt_path",
]


def _is_local(path: str) -> bool:
    return "://" not in str(path) or str(path).startswith("file://")


class AtomicModelCheckpoint(ModelCheckpoint):
    """``ModelCheckpoint`` that writes checkpoints atomically (temporary file + ``os.replace``).

    Takes the arguments of :class:`lightning.pytorch.callbacks.ModelCheckpoint`. Remote (fsspec URL) paths
    fall back to Lightning's ordinary write.
    """

    def _save_checkpoint(self, trainer: pl.Trainer, filepath: str) -> None:
        if not _is_local(filepath):
            super()._save_checkpoint(trainer, filepath)
            return
        filepath = str(filepath).removeprefix("file://")
        tmp = os.path.join(os.path.dirname(filepath) or ".", f".{os.path.basename(filepath)}.tmp")
        # Strategy.save_checkpoint writes on global rank 0 only and ends with a barrier.
        trainer.save_checkpoint(tmp, self.save_weights_only)
        if trainer.is_global_zero:
            try:
                with open(tmp, "rb+") as f:
                    os.fsync(f.fileno())
                os.replace(tmp, filepath)
            except BaseException:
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


def find_checkpoint(path: str | os.PathLike, prefer: tuple[str, ...] = ("last",), label: str = "ckpt_path") -> Path:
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


def resolve_ckpt_path(ckpt_path: str | os.PathLike | None, output_dir: str | os.PathLike,
                      must_exist: bool = False, prefer: tuple[str, ...] = ("last",)) -> str | None:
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
