"""Logging helpers: one ``safemap_geo`` logger hierarchy, rank-zero aware, configured once."""

from __future__ import annotations

import logging
import os

__all__ = [
    "KNOWN_WARNINGS",
    "LIGHTNING_CHATTER",
    "get_logger",
    "is_rank_zero",
    "quiet_library_output",
    "route_lightning_logs",
]

_FORMAT = "[%(asctime)s][%(name)s][%(levelname)s] %(message)s"

#: Lightning's lines that say nothing about the run: advertising tips, and a note that the summary is ours
LIGHTNING_CHATTER: tuple[str, ...] = ("💡 Tip:", "Trainer already configured with model summary callbacks")
#: deprecation warnings raised inside the installed libraries (nothing a user's code or config does)
KNOWN_WARNINGS: tuple[str, ...] = (r"`isinstance\(treespec, LeafSpec\)` is deprecated",)


def is_rank_zero() -> bool:
    """Whether this process is global rank 0 (from the usual ``RANK`` / ``LOCAL_RANK`` / ``NODE_RANK``
    variables)."""
    for var in ("RANK", "SLURM_PROCID", "JSM_NAMESPACE_RANK"):
        if var in os.environ:
            return int(os.environ[var]) == 0
    return int(os.environ.get("LOCAL_RANK", 0)) == 0 and int(os.environ.get("NODE_RANK", 0)) == 0


class _FallbackHandler(logging.StreamHandler):
    """Prints to stderr only while the root logger has no handler (before/without Hydra's logging setup)."""

    def emit(self, record: logging.LogRecord) -> None:
        if not logging.getLogger().handlers:
            super().emit(record)


class _RankZeroFilter(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        return record.levelno >= logging.WARNING or is_rank_zero()


def get_logger(name: str = "safemap_geo") -> logging.Logger:
    """A logger under ``safemap_geo``; INFO and below are printed by global rank 0 only.

    Records propagate to the root logger's handlers (Hydra's console and run log file); while the root has
    none, a fallback handler prints them to stderr.
    """
    if not name.startswith("safemap_geo"):
        name = f"safemap_geo.{name}"
    root = logging.getLogger("safemap_geo")
    if not getattr(root, "_safemap_configured", False):
        root.addFilter(_RankZeroFilter())
        handler = _FallbackHandler()
        handler.setFormatter(logging.Formatter(_FORMAT))
        root.addHandler(handler)
        if root.level == logging.NOTSET:
            root.setLevel(logging.INFO)
        root._safemap_configured = True  # type: ignore[attr-defined]
    logger = logging.getLogger(name)
    if logger is not root and not any(isinstance(f, _RankZeroFilter) for f in logger.filters):
        logger.addFilter(_RankZeroFilter())
    return logger


def _verbose() -> bool:
    """Whether the run logs at DEBUG (``hydra.verbose=true``): then nothing is held back."""
    return logging.getLogger().isEnabledFor(logging.DEBUG) or logging.getLogger("lightning").isEnabledFor(
        logging.DEBUG
    )


class _ChatterFilter(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        return _verbose() or not str(record.msg).startswith(LIGHTNING_CHATTER)


def quiet_library_output() -> None:
    """Hold back :data:`LIGHTNING_CHATTER` and the :data:`KNOWN_WARNINGS`, unless the run is verbose
    (``hydra.verbose=true``, or the root logger at DEBUG when this is called)."""
    lightning_info = logging.getLogger("lightning.pytorch.utilities.rank_zero")
    if not any(isinstance(f, _ChatterFilter) for f in lightning_info.filters):
        lightning_info.addFilter(_ChatterFilter())
    if not _verbose():
        import warnings

        for message in KNOWN_WARNINGS:
            warnings.filterwarnings("ignore", message=message)


def route_lightning_logs() -> None:
    """Let Lightning's log records reach the root handlers only (Hydra's console and log file).

    Lightning adds its own console handler to ``lightning.pytorch`` / ``lightning.fabric``; under Hydra every
    message would then print twice. Call after Hydra configured logging. Library chatter is held back
    (:func:`quiet_library_output`).
    """
    quiet_library_output()
    if not logging.getLogger().handlers:
        return
    import lightning.pytorch  # noqa: F401  (its import adds the handlers removed here)

    for name in ("lightning.pytorch", "lightning.fabric", "lightning"):
        lg = logging.getLogger(name)
        for h in list(lg.handlers):
            lg.removeHandler(h)
        lg.propagate = True
