"""Divider clean-up for lane-graph maps (Argoverse 2), the three steps of StreamMapNet's ``AV2MapExtractor``
(MapTR's AV2 converter applies the same ones).

An Argoverse 2 map stores lane *segments*, each with its own left and right boundary; a painted line between
two lanes is therefore stored twice (once per lane), a lane's outer boundary often runs along the edge of the
drivable area, and a long line is cut into as many pieces as there are consecutive segments. After clipping
to the window, in the ego frame:

1. :func:`remove_repeated_lines`: a line that overlaps a line kept before it is dropped (greedy, in order);
2. :func:`remove_lines_on`: a divider that overlaps a road boundary is dropped;
3. :func:`connect_lines`: lines whose ends meet (within :data:`CONNECT_TOLERANCE_M`) are joined, greedily.

Two lines *overlap* when the intersection of their :data:`OVERLAP_BUFFER_M` buffers has an area above
:data:`OVERLAP_FRACTION` times the shorter line's length (m^2 against m): two copies of one line overlap
(about ``0.6 L``), parallel lines more than 0.4 m apart do not, and lines that only cross do not unless the
shorter one is under about 1.8 m.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from shapely.geometry import LineString

__all__ = [
    "CONNECT_TOLERANCE_M",
    "OVERLAP_BUFFER_M",
    "OVERLAP_FRACTION",
    "clean_dividers",
    "connect_lines",
    "lines_overlap",
    "remove_lines_on",
    "remove_repeated_lines",
]

OVERLAP_BUFFER_M = 0.3
OVERLAP_FRACTION = 0.2
CONNECT_TOLERANCE_M = 0.1
_SAME_POINT_M = 1e-6  # ends this close are one point when joined (else the gap is bridged)


def _boxes_meet(a: tuple, b: tuple) -> bool:
    return a[0] <= b[2] and b[0] <= a[2] and a[1] <= b[3] and b[1] <= a[3]


class _Buffered:
    """A line with its buffer and the buffer's bounds (computed once)."""

    def __init__(self, line: LineString) -> None:
        self.line = line
        self.area = line.buffer(OVERLAP_BUFFER_M)
        self.bounds = self.area.bounds

    def overlaps(self, other: _Buffered) -> bool:
        if not _boxes_meet(self.bounds, other.bounds):
            return False
        limit = OVERLAP_FRACTION * min(self.line.length, other.line.length)
        return self.area.intersection(other.area).area > limit


def lines_overlap(a: LineString, b: LineString) -> bool:
    """Whether two lines overlap (module docstring: buffers of 0.3 m meeting over more than 0.2 x the shorter
    length)."""
    return _Buffered(a).overlaps(_Buffered(b))


def remove_repeated_lines(lines: Sequence[LineString]) -> list[LineString]:
    """``lines`` without those that overlap a line kept before them (order kept: the first copy wins)."""
    kept: list[_Buffered] = []
    for line in lines:
        b = _Buffered(line)
        if not any(b.overlaps(k) for k in kept):
            kept.append(b)
    return [k.line for k in kept]


def remove_lines_on(lines: Sequence[LineString], others: Sequence[LineString]) -> list[LineString]:
    """``lines`` without those that overlap any of ``others`` (dividers lying on a road boundary)."""
    walls = [_Buffered(o) for o in others]
    return [line for line in lines if not any(_Buffered(line).overlaps(w) for w in walls)]


def _join(a: np.ndarray, b: np.ndarray, tolerance: float) -> np.ndarray | None:
    """``a`` and ``b`` (P, 2) joined into one polyline when an end of ``a`` meets an end of ``b`` (checked
    start-start, start-end, end-start, end-end; the first that meets decides), else None."""
    ends = (
        (a[0], b[0], lambda: (b[::-1], a)),
        (a[0], b[-1], lambda: (b, a)),
        (a[-1], b[0], lambda: (a, b)),
        (a[-1], b[-1], lambda: (a, b[::-1])),
    )
    for p, q, order in ends:
        gap = float(np.hypot(*(p - q)))
        if gap < tolerance:
            first, second = order()
            return np.concatenate([first, second[1:] if gap < _SAME_POINT_M else second])
    return None


def connect_lines(lines: Sequence[LineString], tolerance: float = CONNECT_TOLERANCE_M) -> list[LineString]:
    """Join lines whose ends meet within ``tolerance`` (m), greedily: the first pending line absorbs the
    first later line that meets it, again and again, then is done; the next pending line goes on."""
    if tolerance <= 0:
        raise ValueError(f"tolerance must be > 0, got {tolerance}")
    pending = [np.asarray(line.coords, dtype=np.float64)[:, :2] for line in lines]
    out: list[LineString] = []
    while pending:
        current = pending.pop(0)
        joined = True
        while joined:
            joined = False
            for j, other in enumerate(pending):
                merged = _join(current, other, tolerance)
                if merged is not None:
                    current, joined = merged, True
                    pending.pop(j)
                    break
        out.append(LineString(current))
    return out


def clean_dividers(dividers: Sequence[LineString], boundaries: Sequence[LineString]) -> list[LineString]:
    """The three steps in order: repeated lines removed, lines on ``boundaries`` removed, pieces joined.

    Args:
        dividers: the painted lane boundaries clipped to the window (ego frame), in map order.
        boundaries: every road-boundary piece of the same window (none dropped for length).
    """
    return connect_lines(remove_lines_on(remove_repeated_lines(dividers), boundaries))
