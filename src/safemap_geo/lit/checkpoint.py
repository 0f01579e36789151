"""Checkpoints: atomic writes, ``ckpt_path=last`` resolution and loading with clear errors.

:class:`AtomicModelCheckpoint` is Lightning's ``ModelCheckpoint`` whose every write (``last.ckpt``, the best
checkpoint, periodic ones) goes to a temporary file in the same directory that is then ``os.replace``d over
the destination, so an interrupted run never leaves a truncated ``last.ckpt`` behind: a resume always finds
either the previous complete checkpoint or the new one.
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

__all__ = ["AtomicModelCheckpoint", "load_checkpoint", "resolve_ckpt_path"]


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


def resolve_ckpt_path(ckpt_path: str | os.PathLike | None, output_dir: str | os.PathLike,
                      must_exist: bool = False) -> str | None:
    """Turn the ``ckpt_path`` config value into a checkpoint file (or None to start fresh).

    Args:
        ckpt_path: None (fresh run); ``"last"`` (``<output_dir>/checkpoints/last.ckpt`` of this run directory,
            None when it does not exist yet, so re-running a command with ``ckpt_path=last`` resumes an
            interrupted run and starts a new one otherwise); a run directory (its ``checkpoints/last.ckpt``);
            or a checkpoint file.
        output_dir: the run directory.
        must_exist: raise instead of returning None when ``"last"`` finds no checkpoint.

    Raises:
        ValueError: a given path that does not exist, or a directory without ``checkpoints/last.ckpt``.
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
    path = Path(ckpt_path).expanduser()
    if path.is_dir():
        last = path / "checkpoints" / "last.ckpt"
        if not last.is_file():
            raise ValueError(f"ckpt_path={ckpt_path}: directory has no checkpoints/last.ckpt")
        return str(last)
    if not path.is_file():
        raise ValueError(f"ckpt_path={ckpt_path}: no such checkpoint file")
    return str(path)


def load_checkpoint(path: str | os.PathLike) -> dict[str, Any]:
    """Load a checkpoint written by ``safemap-train`` onto the CPU.

    Our checkpoints hold plain Python containers (the resolved run config) besides tensors; they are
    trusted files of this project, loaded with ``weights_only=False``.

    Raises:
        ValueError: missing file, unreadable/corrupt file, or a file that is not a Lightning checkpoint.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"ckpt_path={path}: no such checkpoint file")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:  # any unpickling error means a corrupt file
        raise ValueError(f"ckpt_path={path}: not a readable checkpoint ({type(e).__name__}: {e})") from None
    if not isinstance(ckpt, dict) or "state_dict" not in ckpt:
        raise ValueError(f"ckpt_path={path}: not a Lightning checkpoint (no 'state_dict')")
    return ckpt
