"""MapBench / RoboBEV robustness metrics and missing-view summaries."""

from __future__ import annotations

import pytest

from safemap_geo.eval.robustness import (
    corruption_error,
    mean_corruption_error,
    mean_resilience_rate,
    missing_view_summary,
    resilience_rate,
    robustness_summary,
)

# MapBench's published MapTR camera row: clean 50.3 mAP and the per-corruption means over severities.
MAPTR_CLEAN = 0.503
MAPTR_MEANS = {
    "camera_crash": 0.150,
    "frame_lost": 0.142,
    "color_quant": 0.354,
    "motion_blur": 0.235,
    "brightness": 0.443,
    "low_light": 0.227,
    "fog": 0.385,
    "snow": 0.038,
}


def test_mapbench_maptr_camera_row_mrr():
    # with per-corruption means m_i, RR_i = m_i / clean; MapBench prints 49.3 (rounded inputs give 49.1)
    for m in MAPTR_MEANS.values():
        assert resilience_rate(m, MAPTR_CLEAN) == pytest.approx(m / MAPTR_CLEAN)
    assert round(100 * mean_resilience_rate(MAPTR_MEANS, MAPTR_CLEAN), 1) == 49.1


def test_resilience_rate_over_levels():
    assert resilience_rate([0.4, 0.3, 0.2], 0.5) == pytest.approx(0.9 / 1.5)
    assert resilience_rate([0.5, 0.5, 0.5], 0.5) == pytest.approx(1.0)


def test_corruption_error_and_baseline_is_one():
    base = {"fog": [0.4, 0.3, 0.2], "snow": [0.1, 0.05, 0.0]}
    assert corruption_error(base["fog"], base["fog"]) == pytest.approx(1.0)
    assert mean_corruption_error(base, base) == pytest.approx(1.0)
    better = {"fog": [0.5, 0.4, 0.3], "snow": [0.2, 0.1, 0.05]}
    assert corruption_error(better["fog"], base["fog"]) == pytest.approx(
        (0.5 + 0.6 + 0.7) / (0.6 + 0.7 + 0.8)
    )
    assert mean_corruption_error(better, base) < 1.0


def test_robustness_summary():
    base = {"fog": [0.4, 0.3, 0.2]}
    s = robustness_summary({"fog": [0.5, 0.4, 0.3]}, 0.6, base)
    assert s["RR"]["fog"] == pytest.approx(1.2 / 1.8) and s["mRR"] == s["RR"]["fog"]
    assert s["mCE"] == pytest.approx(1.8 / 2.1)
    assert robustness_summary({"fog": 0.3}, 0.6)["mCE"] is None


def test_missing_view_summary():
    views = {"FRONT": 0.30, "FRONT_RIGHT": 0.45, "BACK": 0.36}
    s = missing_view_summary(views, full=0.5)
    assert s["mean"] == pytest.approx(0.37)
    assert s["worst"] == "FRONT" and s["best"] == "FRONT_RIGHT"
    assert s["mRR"] == pytest.approx(0.37 / 0.5)
    assert s["RR"]["BACK"] == pytest.approx(0.72)
    assert missing_view_summary(views)["mRR"] is None


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: resilience_rate([50.0], 60.0), "fractions"),
        (lambda: resilience_rate([0.5], 0.0), "> 0"),
        (lambda: resilience_rate([], 0.5), "non-empty"),
        (lambda: resilience_rate([float("nan")], 0.5), "finite"),
        (lambda: corruption_error([0.5, 0.4], [0.5]), "severity levels"),
        (lambda: corruption_error([0.5], [1.0]), "undefined"),
        (lambda: mean_corruption_error({"fog": 0.3}, {"snow": 0.2}), "lacks"),
        (lambda: mean_resilience_rate({}, 0.5), "no corruptions"),
        (lambda: missing_view_summary({}), "no views"),
    ],
)
def test_errors(call, match):
    with pytest.raises(ValueError, match=match):
        call()
