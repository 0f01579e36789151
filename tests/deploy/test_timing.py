"""Tests of safemap_geo.deploy.timing: interleaved rounds, cycling masks and the speed report."""

from __future__ import annotations

import time

import pytest
import torch

from safemap_geo.deploy.timing import SpeedReport, compare_speed, cycling_mask, interleaved_median_ms


def test_cycling_mask_misses_each_camera_in_turn():
    assert cycling_mask(0, 6).tolist() == [[False, True, True, True, True, True]]
    assert cycling_mask(7, 6).tolist() == [[True, False, True, True, True, True]]
    assert cycling_mask(-1, 6)[0, 5].item() is False  # warm-up rounds cycle too
    assert cycling_mask(3, 6, missing=False).all()
    with pytest.raises(ValueError, match="at least 2 cameras"):
        cycling_mask(0, 1)


def test_interleaved_rounds_time_every_case_with_the_same_masks():
    seen: dict[str, list[int]] = {"fast": [], "slow": []}

    def case(name, seconds):
        def fn(mask):
            seen[name].append(int((~mask[0]).nonzero()[0]))
            time.sleep(seconds)

        return fn

    med = interleaved_median_ms({"fast": case("fast", 0.0), "slow": case("slow", 0.004)}, 3, 1, 4)
    assert seen["fast"] == seen["slow"] == [2, 0, 1, 2, 0]  # one warm-up round, then cameras 0, 1, 2, 0
    assert med["slow"] >= 4.0 > med["fast"]
    with pytest.raises(ValueError, match="repeats"):
        interleaved_median_ms({"fast": case("fast", 0.0)}, 3, 0, 0)


class _SlowerRunner:
    """A runner double: the eager model, then a fixed extra delay (so the ratio must come out below 1)."""

    threads = 1

    def __init__(self, model, delay):
        self.model, self.delay = model, delay

    def __call__(self, images, mask):
        out = self.model(images, mask)
        time.sleep(self.delay)
        return out


def test_compare_speed_reports_the_measured_ratio(tiny_model):
    model = tiny_model("baseline").eval()
    report = compare_speed(model, _SlowerRunner(model, 0.01), repeats=3, warmup=1)
    assert isinstance(report, SpeedReport)
    assert report.ort_ms >= report.eager_ms + 10.0 and report.ratio < 1.0
    assert report.ratio == pytest.approx(report.eager_ms / report.ort_ms)
    assert report.torch_threads == torch.get_num_threads() and report.ort_threads == 1
    assert report.as_dict()["repeats"] == 3 and f"{report.ratio:.2f}x" in report.line()
