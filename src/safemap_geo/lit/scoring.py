"""What the evaluation scores: the metric, its threshold set, the map range and the further metrics.

:class:`Scoring` is read from ``eval.metric``, ``eval.thresholds``, ``eval.range`` and ``eval.also``
(:func:`scoring_from_config`) and applied by :func:`score_rows` to one condition's predictions: the row's
``mAP`` / ``AP`` are those of ``metric`` with ``thresholds``, every row names them (``metric``,
``thresholds``, ``range``), and ``metrics`` holds the further metrics asked for: ``iou`` (IoU AP with
AP@0.5 and AP@0.75), ``chamfer`` (Chamfer AP with the chosen set when the row's metric is IoU) and ``cmap``
(MapTracker's C-mAP of the full condition on sequence data, :mod:`~safemap_geo.lit.sequence_metrics`).
With the default scoring (Chamfer AP, MapTR's thresholds, the model's window) the numbers are the
evaluator's default ones.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from safemap_geo.eval.chamfer_ap import evaluate
from safemap_geo.eval.consistency import SCORE_THRESHOLD
from safemap_geo.eval.thresholds import IOU_REPORTED, LONG_RANGE, check_metric, threshold_set
from safemap_geo.eval.window import check_window, clip_samples
from safemap_geo.geometry.bev_grid import WINDOW

__all__ = ["ALSO", "RANGES", "Scoring", "range_label", "resolve_range", "score_rows", "scoring_from_config"]

#: the named map ranges of ``eval.range``
RANGES: dict[str, tuple[tuple[float, float], tuple[float, float]]] = {
    "maptr": WINDOW,
    "long_range": LONG_RANGE,
}
#: the further metrics ``eval.also`` may ask for
ALSO: tuple[str, ...] = ("chamfer", "iou", "cmap")


@dataclass(frozen=True)
class Scoring:
    """The scoring of every condition.

    Attributes:
        metric: ``chamfer`` or ``iou``; thresholds: the set's name or a list (None: the metric's default).
        window: the map range GT and predictions are clipped to (None: no clipping, the model's window).
        window_label: the range as rows name it (``60x30``).
        also: further metrics (:data:`ALSO`); cmap_score_threshold: C-mAP's confidence cut (MapTracker 0.4).
    """

    metric: str = "chamfer"
    thresholds: Any = None
    window: Any = None
    window_label: str = ""
    also: tuple[str, ...] = ()
    cmap_score_threshold: float = SCORE_THRESHOLD


def range_label(window: Any) -> str:
    """``((x0, x1), (y0, y1))`` -> ``"<x extent>x<y extent>"`` in metres, e.g. ``60x30``."""
    (x0, x1), (y0, y1) = check_window(window)
    return f"{x1 - x0:g}x{y1 - y0:g}"


def resolve_range(spec: Any, grid_window: Any) -> tuple[Any, str]:
    """``eval.range`` -> (window to clip to or None, its label); null: the model's window, not clipped."""
    if spec is None:
        return None, range_label(grid_window)
    if isinstance(spec, str):
        if spec not in RANGES:
            raise ValueError(
                f"eval.range must be one of {sorted(RANGES)}, null or [[x0, x1], [y0, y1]], got {spec!r}"
            )
        spec = RANGES[spec]
    window = check_window(spec)
    return window, range_label(window)


def scoring_from_config(ev: Mapping[str, Any], grid_window: Any) -> Scoring:
    """:class:`Scoring` from the ``eval`` config node (checked: unknown names are a ValueError)."""
    metric = check_metric(str(ev.get("metric", "chamfer")))
    thresholds = ev.get("thresholds")
    if thresholds is not None and not isinstance(thresholds, str):
        thresholds = [float(t) for t in thresholds]
    threshold_set(thresholds, metric)  # checked now, not after the benchmark
    window, label = resolve_range(ev.get("range"), grid_window)
    also = tuple(str(a) for a in (ev.get("also") or ()))
    unknown = sorted(set(also) - set(ALSO))
    if unknown:
        raise ValueError(f"eval.also: unknown metric(s) {unknown}; known: {list(ALSO)}")
    cut = float(ev.get("cmap_score_threshold", SCORE_THRESHOLD))
    return Scoring(metric, thresholds, window, label, also, cut)


def _summary(result: Mapping[str, Any]) -> dict[str, Any]:
    """An evaluator result as a row's ``metrics`` entry: mAP, AP per class, the set (IoU: mAP@0.5, 0.75)."""
    out = {"mAP": float(result["mAP"]), "AP": {str(k): float(v) for k, v in result["AP"].items()}}
    out["thresholds"] = result["threshold_set"]
    if result["metric"] == "iou":
        for t in IOU_REPORTED:
            out[f"mAP@{t:g}"] = float(result["mAP_thr"][t])
    return out


def score_rows(
    predictions: Sequence[Mapping[str, Any]],
    ground_truths: Sequence[Mapping[str, Any]],
    class_names: Sequence[str],
    scoring: Scoring,
    return_matches: bool = False,
) -> dict[str, Any]:
    """One condition's row values: ``mAP``, ``AP``, ``metric``, ``thresholds``, ``range``, ``metrics`` (the
    further metrics but C-mAP, which needs the sequences) and, asked, ``matches``."""
    if scoring.window is not None:
        predictions = clip_samples(predictions, scoring.window)
        ground_truths = clip_samples(ground_truths, scoring.window)
    names = tuple(class_names)
    result = evaluate(
        list(predictions),
        list(ground_truths),
        names,
        scoring.thresholds,
        metric=scoring.metric,
        return_matches=return_matches,
    )
    out = {"mAP": float(result["mAP"]), "AP": {str(k): float(v) for k, v in result["AP"].items()}}
    out.update(metric=scoring.metric, thresholds=result["threshold_set"], range=scoring.window_label)
    if scoring.metric == "iou":
        out["metrics"] = {"iou": _summary(result)}
    extra = {}
    for name in scoring.also:
        if name in ("chamfer", "iou") and name != scoring.metric:
            chosen = scoring.thresholds if name == "chamfer" else None
            extra[name] = _summary(
                evaluate(list(predictions), list(ground_truths), names, chosen, metric=name)
            )
    if extra:
        out["metrics"] = {**out.get("metrics", {}), **extra}
    if return_matches:
        out["matches"] = result["matches"]
    return out
