"""The metrics of a vectorized map and their threshold sets, by name.

- ``chamfer`` (MapTR's Chamfer AP): thresholds in metres, ``maptr`` = {0.5, 1.0, 1.5} by default;
  ``strict`` = {0.2, 0.5, 1.0} (MapQR's mAP1); ``long_range`` = {1.0, 1.5, 2.0} (StreamMapNet and
  MapTracker, with the 100 m x 50 m window :data:`LONG_RANGE`).
- ``iou`` (MapTRv2's IoU AP): IoU thresholds ``iou`` = 0.50:0.05:0.95, reported with AP@0.5 and AP@0.75.

A set is named in every report row, so that numbers of different sets are never compared unawares; a list
of numbers given instead of a name is named by its values (``custom:0.3,0.6``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = [
    "DEFAULT_SET",
    "IOU_REPORTED",
    "IOU_THRESHOLDS",
    "LONG_RANGE",
    "METRICS",
    "THRESHOLD_SETS",
    "check_metric",
    "check_thresholds",
    "threshold_set",
]

METRICS: tuple[str, ...] = ("chamfer", "iou")
#: MapTRv2's IoU thresholds, np.linspace(0.5, 0.95, 10) rounded to two decimals
IOU_THRESHOLDS: tuple[float, ...] = tuple(float(t) for t in np.round(np.linspace(0.5, 0.95, 10), 2))
#: the IoU thresholds whose AP MapTRv2 reports besides the mean
IOU_REPORTED: tuple[float, ...] = (0.5, 0.75)
THRESHOLD_SETS: dict[str, tuple[float, ...]] = {
    "maptr": (0.5, 1.0, 1.5),
    "strict": (0.2, 0.5, 1.0),
    "long_range": (1.0, 1.5, 2.0),
    "iou": IOU_THRESHOLDS,
}
#: the set each metric uses when none is given
DEFAULT_SET: dict[str, str] = {"chamfer": "maptr", "iou": "iou"}
#: StreamMapNet's and MapTracker's long-range window ((x_min, x_max), (y_min, y_max)): 100 m x 50 m
LONG_RANGE: tuple[tuple[float, float], tuple[float, float]] = ((-50.0, 50.0), (-25.0, 25.0))
_MAX_CHAMFER = 100.0  # MapTR's score of a pair that cannot match is -100: thresholds stay below


def check_metric(metric: Any) -> str:
    """``metric`` if it is one of :data:`METRICS`, else ValueError."""
    if metric not in METRICS:
        raise ValueError(f"metric must be one of {list(METRICS)}, got {metric!r}")
    return str(metric)


def check_thresholds(thresholds: Sequence[float], metric: str = "chamfer") -> tuple[float, ...]:
    """Thresholds as floats: non-empty, Chamfer ones in (0, 100) metres, IoU ones in (0, 1]."""
    try:
        thr = tuple(float(t) for t in thresholds)
    except (TypeError, ValueError):
        raise ValueError(f"thresholds must be a list of numbers, got {thresholds!r}") from None
    if check_metric(metric) == "iou":
        if not thr or any(not (0.0 < t <= 1.0) for t in thr):
            raise ValueError(f"IoU thresholds must be non-empty and in (0, 1], got {list(thresholds)}")
    elif not thr or any(not (0.0 < t < _MAX_CHAMFER) for t in thr):
        raise ValueError(f"thresholds must be non-empty and in (0, 100) metres, got {list(thresholds)}")
    return thr


def threshold_set(spec: Any = None, metric: str = "chamfer") -> tuple[str, tuple[float, ...]]:
    """The name and thresholds of ``spec`` for ``metric``.

    Args:
        spec: None (the metric's default set), a set name of :data:`THRESHOLD_SETS` or a list of numbers.
        metric: ``chamfer`` or ``iou``.

    Returns:
        ``(name, thresholds)``: a list is named ``custom:<values>``, or by the set it equals.

    Raises:
        ValueError: an unknown name, a set of the other metric, or thresholds out of range.
    """
    metric = check_metric(metric)
    if spec is None:
        spec = DEFAULT_SET[metric]
    if isinstance(spec, str):
        if spec not in THRESHOLD_SETS:
            raise ValueError(f"unknown threshold set {spec!r}; known: {sorted(THRESHOLD_SETS)} or a list")
        if (spec == "iou") != (metric == "iou"):
            raise ValueError(f"threshold set {spec!r} is not a set of the {metric!r} metric")
        return spec, check_thresholds(THRESHOLD_SETS[spec], metric)
    if isinstance(spec, bytes) or not isinstance(spec, Sequence):
        raise ValueError(f"thresholds must be a set name or a list of numbers, got {spec!r}")
    thr = check_thresholds(spec, metric)
    for name, values in THRESHOLD_SETS.items():
        if values == thr and (name == "iou") == (metric == "iou"):
            return name, thr
    return "custom:" + ",".join(f"{t:g}" for t in thr), thr
