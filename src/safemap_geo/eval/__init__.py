"""Evaluation: MapTR's Chamfer AP, MapBench robustness metrics (mRR, mCE), result reports.

Depends on numpy, scipy, shapely and (for plots) matplotlib only; imports no model, no torch and nothing else
of the project but its atomic file writers (``safemap_geo.utils.io``).
"""

from .chamfer_ap import (
    DEFAULT_THRESHOLDS,
    average_precision,
    decode_predictions,
    evaluate,
    resample_polylines,
    score_matrix,
)
from .conditions import Condition, parse_condition
from .io import DEFAULT_CLASS_NAMES, pack_samples
from .report import (
    format_metrics,
    gather_reports,
    load_report,
    plot_corruptions,
    plot_missing_views,
    plot_random_k,
    rows_to_csv,
    rows_to_markdown,
    summarize,
    write_report,
)
from .robustness import (
    corruption_error,
    mean_corruption_error,
    mean_resilience_rate,
    missing_view_summary,
    resilience_rate,
    robustness_summary,
)
from .vector_files import align_samples, load_samples, samples_to_json

__all__ = [
    "Condition",
    "DEFAULT_CLASS_NAMES",
    "DEFAULT_THRESHOLDS",
    "align_samples",
    "average_precision",
    "corruption_error",
    "decode_predictions",
    "evaluate",
    "format_metrics",
    "gather_reports",
    "load_report",
    "load_samples",
    "mean_corruption_error",
    "mean_resilience_rate",
    "missing_view_summary",
    "pack_samples",
    "parse_condition",
    "plot_corruptions",
    "plot_missing_views",
    "plot_random_k",
    "resample_polylines",
    "resilience_rate",
    "robustness_summary",
    "rows_to_csv",
    "rows_to_markdown",
    "samples_to_json",
    "score_matrix",
    "summarize",
    "write_report",
]
