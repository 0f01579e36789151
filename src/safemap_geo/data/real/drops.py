"""Bad samples of the real-data index scan: why a sample cannot be read, and the drops counted per reason
while an index is built (:mod:`~safemap_geo.data.real.base`).

A bad sample raises one ValueError line naming the file or token, unless ``skip_missing``: then it is
dropped, counted per reason in the index's ``dropped`` and logged once per reason when a data set opens the
index. An index with no samples is an error (:func:`require_samples`).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from typing import Any

__all__ = ["BadSample", "Drops", "log_drops", "require_samples"]

log = logging.getLogger(__name__)


class BadSample(Exception):
    """A sample that cannot be read: ``reason`` (a short key, e.g. ``corrupt_image``) and the message."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


class Drops:
    """The samples dropped while an index is built: counted per reason, with each reason's first message.

    Args:
        skip_missing: drop (and count) bad samples; else :meth:`add` raises.
    """

    def __init__(self, skip_missing: bool) -> None:
        self.skip_missing = bool(skip_missing)
        self.counts: dict[str, int] = {}
        self.first: dict[str, str] = {}

    def add(self, error: BadSample, always: bool = False) -> None:
        """Count ``error``; without ``skip_missing`` (and unless ``always``) raise it as one ValueError line
        instead, with the hint to set ``data.skip_missing=true``."""
        if not (self.skip_missing or always):
            raise ValueError(f"{error} (data.skip_missing=true drops such samples)") from None
        self.counts[error.reason] = self.counts.get(error.reason, 0) + 1
        self.first.setdefault(error.reason, str(error))

    def record(self) -> dict[str, Any]:
        """The index entries: ``dropped`` (reason -> count) and ``dropped_first`` (reason -> message)."""
        return {"dropped": dict(self.counts), "dropped_first": dict(self.first)}


def require_samples(samples: Sequence, drops: Drops, what: str) -> None:
    """Raise a ValueError naming ``what`` (the source and split) when ``samples`` is empty."""
    if samples:
        return
    if drops.counts:
        raise ValueError(f"{what}: no samples; every one was dropped ({drops.counts}; first: {drops.first})")
    raise ValueError(f"{what}: no samples")


def log_drops(index: Mapping[str, Any], what: str) -> None:
    """One warning per reason for the samples an index dropped."""
    first = index.get("dropped_first", {})
    for reason, count in sorted(index.get("dropped", {}).items()):
        log.warning("%s: %d dropped (%s), e.g. %s", what, count, reason, first.get(reason, "-"))
