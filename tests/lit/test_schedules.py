import math

import pytest
import torch

from safemap_geo.lit.schedules import WarmupCosine, warmup_cosine


def test_warmup_then_cosine_shape():
    f = WarmupCosine(warmup_steps=10, total_steps=110, warmup_ratio=0.0, min_lr_ratio=0.0)
    assert f(0) == 0.0
    assert f(5) == pytest.approx(0.5)
    assert f(10) == pytest.approx(1.0)
    assert f(60) == pytest.approx(0.5)
    assert f(110) == pytest.approx(0.0, abs=1e-12)
    assert f(500) == pytest.approx(0.0, abs=1e-12)
    vals = [f(s) for s in range(10, 111)]
    assert all(a >= b for a, b in zip(vals, vals[1:]))


def test_lambda_lr_steps_and_state_roundtrip():
    p = torch.nn.Parameter(torch.zeros(1))
    opt = torch.optim.AdamW([p], lr=1.0)
    sched = warmup_cosine(opt, total_steps=20, warmup_steps=4, warmup_ratio=0.25, min_lr_ratio=0.1)
    assert opt.param_groups[0]["lr"] == pytest.approx(0.25)
    for _ in range(4):
        opt.step()
        sched.step()
    assert opt.param_groups[0]["lr"] == pytest.approx(1.0)
    state = sched.state_dict()
    opt2 = torch.optim.AdamW([p], lr=1.0)
    sched2 = warmup_cosine(opt2, total_steps=20, warmup_steps=4)
    sched2.load_state_dict(state)
    assert sched2.last_epoch == 4
    assert sched2.lr_lambdas[0].min_lr_ratio == 0.1
    expected = 0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * 1 / 16))
    assert WarmupCosine(4, 20, 0.25, 0.1)(5) == pytest.approx(expected)


@pytest.mark.parametrize("kw", [{"warmup_steps": -1}, {"total_steps": 0}, {"min_lr_ratio": 2.0}])
def test_bad_values_raise(kw):
    args = {"warmup_steps": 1, "total_steps": 10} | kw
    with pytest.raises(ValueError, match="scheduler"):
        WarmupCosine(**args)
