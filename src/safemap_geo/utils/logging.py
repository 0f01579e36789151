"""Logging helpers: one ``safemap_geo`` logger hierarchy, rank-zero aware, configured once."""

from __future__ import annotations

import logging
import os

__all__ = ["get_logger", "is_rank_zero", "route_lightning_logs"]

_FORMAT = "[%(asctime)s][%(name)s][%(levelname)s] %(message)s"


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


def route_lightning_logs() -> None:
    """Let Lightning's log records reach the root handlers only (Hydra's console and log file).

    Lightning adds its own console handler to ``lightning.pytorch`` / ``lightning.fabric``; under Hydra every
    message would then print twice. Call after Hydra configured logging.
    """
    if not logging.getLogger().handlers:
        return
    import lightning.pytorch  # noqa: F401  (its import adds the handlers removed here)

    for name in ("lightning.pytorch", "lightning.fabric", "lightning"):
        lg = logging.getLogger(name)
        for h in list(lg.handlers):
            lg.removeHandler(h)
        lg.propagate = True
