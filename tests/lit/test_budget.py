import types

import pytest

from safemap_geo.lit import budget
from safemap_geo.lit.budget import StepTimeEstimate, estimate_seconds


def test_estimate_seconds_counts_remaining_and_later_steps():
    assert estimate_seconds(0.5, 100, 20.0) == pytest.approx(60.0)
    with pytest.raises(ValueError, match="seconds_per_step"):
        estimate_seconds(float("nan"), 1)
    with pytest.raises(ValueError, match="remaining_steps"):
        estimate_seconds(1.0, -1)


def test_step_time_estimate_measures_the_rate_after_warmup(monkeypatch):
    clock = iter(float(t) for t in range(0, 1000, 2))  # 2 s between calls
    monkeypatch.setattr(budget.time, "perf_counter", lambda: next(clock))
    cb = StepTimeEstimate(warmup_steps=10, budget_s=60.0, later_steps=50)
    trainer = types.SimpleNamespace(global_step=0, max_steps=100)
    for step in range(1, 12):
        trainer.global_step = step
        cb.on_train_batch_end(trainer, None, None, None, step - 1)
        if step < 10:
            assert cb.estimate_s is None
    assert cb.seconds_per_step == pytest.approx(2.0)
    assert cb.estimate_s == pytest.approx(2.0 * (90 + 50))  # the estimate is made once, at step 10


def test_step_time_estimate_rejects_bad_values():
    with pytest.raises(ValueError, match="warmup_steps"):
        StepTimeEstimate(warmup_steps=1)
    with pytest.raises(ValueError, match="budget_s"):
        StepTimeEstimate(budget_s=0)


def test_step_cost_counts_steps_after_the_skipped_ones_and_resumes(monkeypatch, tmp_path):
    from safemap_geo.lit.budget import StepCost

    cpu = iter(float(t) for t in range(0, 1000, 3))  # 3 CPU-s between calls
    wall = iter(float(t) for t in range(0, 1000, 2))  # 2 s between calls
    monkeypatch.setattr(budget.time, "process_time", lambda: next(cpu))
    monkeypatch.setattr(budget.time, "perf_counter", lambda: next(wall))
    cb = StepCost(skip_steps=2)
    trainer = types.SimpleNamespace(
        global_step=0, is_global_zero=True, sanity_checking=False, default_root_dir=str(tmp_path)
    )
    for step in range(5):  # steps 0 and 1 are skipped
        trainer.global_step = step
        cb.on_train_batch_start(trainer, None, None, step)
        cb.on_train_batch_end(trainer, None, None, None, step)
    cb.on_validation_end(trainer, None)
    import json

    written = json.loads((tmp_path / "step_cost.json").read_text())
    assert written["steps"] == 3 and written["cpu_s_per_step"] == pytest.approx(3.0)
    assert written["wall_s_per_step"] == pytest.approx(2.0) and written["global_step"] == 4
    again = StepCost(skip_steps=2)
    again.load_state_dict(cb.state_dict())
    assert again.summary(4) == cb.summary(4)
    with pytest.raises(ValueError, match="skip_steps"):
        StepCost(skip_steps=-1)
