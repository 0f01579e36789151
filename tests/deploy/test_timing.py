"""Tests of safemap_geo.deploy.timing: interleaved rounds, cycling masks and the speed report.

The cases advance a fake clock by known amounts, so the reported medians are exact (no real timing).
"""

from __future__ import annotations

import pytest
import torch

from safemap_geo.deploy import timing
from safemap_geo.deploy.timing import SpeedReport, compare_speed, cycling_mask, interleaved_median_ms


class _Clock:
    """A fake ``time.perf_counter``: advanced only by the cases."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


@pytest.fixture()
def clock(monkeypatch):
    fake = _Clock()
    monkeypatch.setattr(timing, "perf_counter", fake)
    return fake


def test_cycling_mask_misses_each_camera_in_turn():
    assert cycling_mask(0, 6).tolist() == [[False, True, True, True, True, True]]
    assert cycling_mask(7, 6).tolist() == [[True, False, True, True, True, True]]
    assert cycling_mask(-1, 6)[0, 5].item() is False  # warm-up rounds cycle too
    assert cycling_mask(3, 6, missing=False).all()
    with pytest.raises(ValueError, match="at least 2 cameras"):
        cycling_mask(0, 1)


def test_interleaved_rounds_time_every_case_with_the_same_masks(clock):
    seen: dict[str, list[int]] = {"fast": [], "slow": []}
    costs = {"fast": [0.001, 0.001, 0.009, 0.001], "slow": [0.004, 0.005, 0.004, 0.006]}

    def case(name):
        def fn(mask):
            seen[name].append(int((~mask[0]).nonzero()[0]))
            if len(seen[name]) > 1:  # the first call is the warm-up round
                clock.now += costs[name][len(seen[name]) - 2]

        return fn

    med = interleaved_median_ms({"fast": case("fast"), "slow": case("slow")}, 3, 1, 4)
    assert seen["fast"] == seen["slow"] == [2, 0, 1, 2, 0]  # one warm-up round, then cameras 0, 1, 2, 0
    assert med == pytest.approx({"fast": 1.0, "slow": 4.5})  # medians: one outlier does not move them
    with pytest.raises(ValueError, match="repeats"):
        interleaved_median_ms({"fast": case("fast")}, 3, 0, 0)


class _Timed:
    """A model or runner double that advances the clock by ``seconds`` per call and records the masks."""

    threads = 2

    def __init__(self, clock, seconds, rig=None):
        self.clock, self.seconds, self.rig, self.masks = clock, seconds, rig, []

    def __call__(self, images, mask):
        assert images.shape == (1, len(self.rig), 3, *self.rig.image_size)
        self.masks.append(mask.clone())
        self.clock.now += self.seconds


def test_compare_speed_reports_the_measured_ratio(clock, rig):
    model = _Timed(clock, 0.030, rig)
    runner = _Timed(clock, 0.020, rig)
    report = compare_speed(model, runner, repeats=5, warmup=2)
    assert isinstance(report, SpeedReport)
    assert (report.eager_ms, report.ort_ms, report.ratio) == pytest.approx((30.0, 20.0, 1.5))
    assert report.torch_threads == torch.get_num_threads() and report.ort_threads == 2
    assert len(model.masks) == len(runner.masks) == 7
    assert all(torch.equal(a, b) and int((~a).sum()) == 1 for a, b in zip(model.masks, runner.masks))
    assert report.as_dict()["repeats"] == 5 and "1.50x" in report.line()
    everyone = compare_speed(model, runner, repeats=1, warmup=0, missing=False)
    assert model.masks[-1].all() and "all views" in everyone.line()
