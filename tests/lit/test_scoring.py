"""eval.metric / eval.thresholds / eval.range / eval.also read into a Scoring, and refused when wrong."""

from __future__ import annotations

import pytest

from safemap_geo.lit.scoring import Scoring, range_label, resolve_range, scoring_from_config

WINDOW = ((-30.0, 30.0), (-15.0, 15.0))


def test_defaults_name_maptr_and_the_models_window():
    s = scoring_from_config({}, WINDOW)
    assert s == Scoring("chamfer", None, None, "60x30", (), 0.4)


def test_named_sets_ranges_and_lists():
    s = scoring_from_config({"metric": "iou", "range": "long_range", "also": ["chamfer", "cmap"]}, WINDOW)
    assert (s.metric, s.window_label, s.also) == ("iou", "100x50", ("chamfer", "cmap"))
    assert s.window == ((-50.0, 50.0), (-25.0, 25.0))
    assert scoring_from_config({"thresholds": [0.3, 0.6]}, WINDOW).thresholds == [0.3, 0.6]
    assert resolve_range([[-10, 10], [-5, 5]], WINDOW) == (((-10.0, 10.0), (-5.0, 5.0)), "20x10")
    assert range_label(WINDOW) == "60x30"


@pytest.mark.parametrize(
    "ev, match",
    [
        ({"metric": "hausdorff"}, "metric must be one of"),
        ({"thresholds": "loose"}, "unknown threshold set"),
        ({"metric": "iou", "thresholds": [2.0]}, "IoU thresholds"),
        ({"range": "huge"}, "eval.range must be one of"),
        ({"range": [[1, 0], [0, 1]]}, "min < max"),
        ({"also": ["map"]}, "eval.also: unknown metric"),
    ],
)
def test_bad_options_are_refused_before_scoring(ev, match):
    with pytest.raises(ValueError, match=match):
        scoring_from_config(ev, WINDOW)
