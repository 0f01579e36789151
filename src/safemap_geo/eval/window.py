"""The evaluation window: GT and predictions clipped to a map range before scoring.

A map range is ``((x_min, x_max), (y_min, y_max))`` in metres in the ego frame (the project's window is
60 m x 30 m; StreamMapNet's and MapTracker's long range :data:`~safemap_geo.eval.thresholds.LONG_RANGE` is
100 m x 50 m). Clipping follows the GT extraction's rule: a polyline is intersected with the window box and
every piece inside becomes an instance of its own (same label, and for a prediction the same score); a
closed polyline (first point == last point: a crossing's outline) is clipped as the polygon it bounds and
each piece's outline, closed, is kept. Pieces with fewer than 2 distinct points are dropped. A polyline that
lies entirely inside the window is kept exactly as it is.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import shapely
from shapely.geometry import LineString, Polygon

from .io import to_numpy

__all__ = ["INSTANCE_KEYS", "check_window", "clip_polyline", "clip_samples"]

#: per-instance keys of a sample that follow its polylines when they are split
INSTANCE_KEYS: tuple[str, ...] = ("labels", "scores", "ids")


def check_window(window: Any) -> tuple[tuple[float, float], tuple[float, float]]:
    """``((x_min, x_max), (y_min, y_max))`` as floats with min < max, else ValueError."""
    try:
        (x0, x1), (y0, y1) = ((float(a), float(b)) for a, b in window)
    except (TypeError, ValueError):
        raise ValueError(
            f"a map range must be ((x_min, x_max), (y_min, y_max)) metres, got {window!r}"
        ) from None
    if not (x0 < x1 and y0 < y1) or not np.isfinite([x0, x1, y0, y1]).all():
        raise ValueError(f"a map range needs finite min < max on both axes, got {window!r}")
    return (x0, x1), (y0, y1)


def _parts(geom: Any, closed: bool) -> list[np.ndarray]:
    """The (P, 2) coordinate arrays of the lines (or, ``closed``, the polygon outlines) in ``geom``."""
    parts = getattr(geom, "geoms", [geom])
    out = []
    for g in parts:
        if g.is_empty:
            continue
        if closed and isinstance(g, Polygon):
            out.append(np.asarray(g.exterior.coords, dtype=np.float64))
        elif not closed and isinstance(g, LineString):
            out.append(np.asarray(g.coords, dtype=np.float64))
    return [p for p in out if p.shape[0] >= 2 and (p != p[:1]).any()]


def clip_polyline(pts: np.ndarray, window: Any) -> list[np.ndarray]:
    """One polyline (P, 2) clipped to the window: its pieces inside, each (Q, 2) float64 (module docstring).

    Returns ``[pts]`` unchanged when every point lies inside the window.
    """
    (x0, x1), (y0, y1) = check_window(window)
    pts = np.asarray(pts, dtype=np.float64)
    if ((pts[:, 0] >= x0) & (pts[:, 0] <= x1) & (pts[:, 1] >= y0) & (pts[:, 1] <= y1)).all():
        return [pts]
    box = shapely.box(x0, y0, x1, y1)
    closed = pts.shape[0] >= 4 and bool((pts[0] == pts[-1]).all())
    if closed:
        poly = shapely.make_valid(Polygon(pts))
        return _parts(poly.intersection(box), closed=True)
    piece = LineString(pts).intersection(box)
    if isinstance(piece, shapely.MultiLineString):
        piece = shapely.line_merge(piece)
    return _parts(piece, closed=False)


def _clip_sample(sample: Mapping[str, Any], window: Any) -> dict[str, Any]:
    """One sample with its polylines clipped and its per-instance keys (:data:`INSTANCE_KEYS`) following."""
    out = dict(sample)
    lines = [np.asarray(to_numpy(p), dtype=np.float64) for p in sample["pts"]]
    keys = [k for k in INSTANCE_KEYS if k in sample]
    values = {k: np.asarray(to_numpy(sample[k])).reshape(-1) for k in keys}
    for k in keys:
        if values[k].shape[0] != len(lines):
            raise ValueError(f"'{k}' has {values[k].shape[0]} entries but 'pts' has {len(lines)} polylines")
    pieces, source = [], []
    for i, p in enumerate(lines):
        malformed = p.ndim != 2 or p.shape[0] < 2 or p.shape[-1] != 2 or not np.isfinite(p).all()
        for q in [p] if malformed else clip_polyline(p, window):  # the evaluator refuses or drops those
            pieces.append(q)
            source.append(i)
    index = np.asarray(source, dtype=np.int64)
    out["pts"] = pieces
    for k in keys:
        out[k] = values[k][index]
    return out


def clip_samples(samples: Sequence[Mapping[str, Any]], window: Any) -> list[dict[str, Any]]:
    """Every sample's polylines clipped to ``window`` (module docstring); other keys are kept.

    Args:
        samples: per-sample dicts with ``pts`` and per-instance ``labels`` (and ``scores`` and ``ids``).
        window: ``((x_min, x_max), (y_min, y_max))`` metres.

    Returns:
        New per-sample dicts; the per-instance arrays are numpy arrays indexed like the new ``pts``.
    """
    check_window(window)
    return [_clip_sample(s, window) for s in samples]
