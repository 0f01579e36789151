"""Tests of safemap_geo.models.dbevc."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from safemap_geo.models.dbevc import DBEVC, bev_distance


def _pair(seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(2, 4, 3, 5, generator=g, requires_grad=True), torch.randn(
        2, 4, 3, 5, generator=g, requires_grad=True
    )


def test_distances_match_their_definitions():
    s, t = _pair()
    assert torch.allclose(bev_distance(s, t, "mse"), F.mse_loss(s, t))
    assert torch.allclose(bev_distance(s, t, "l1"), F.l1_loss(s, t))
    p_t = t.softmax(1)
    kl = (p_t * (p_t.log() - s.log_softmax(1))).sum(1).mean()
    assert torch.allclose(bev_distance(s, t, "kl"), kl)
    # tau^2 scaling with a temperature
    p_t2 = (t / 2).softmax(1)
    kl2 = (p_t2 * (p_t2.log() - (s / 2).log_softmax(1))).sum(1).mean() * 4
    assert torch.allclose(bev_distance(s, t, "kl", tau=2.0), kl2)


@pytest.mark.parametrize("distance", ["mse", "l1", "kl"])
def test_teacher_gets_no_gradient_and_equal_inputs_give_zero(distance):
    s, t = _pair(1)
    loss = bev_distance(s, t, distance)
    loss.backward()
    assert t.grad is None and s.grad is not None and s.grad.abs().sum() > 0
    same = t.detach().clone()
    assert float(bev_distance(same, same, distance)) == pytest.approx(0.0, abs=1e-6)
    # KL is invariant to adding a constant over channels (it compares channel distributions), MSE is not
    shifted = float(bev_distance(same + 3.0, same, distance))
    assert (shifted == pytest.approx(0.0, abs=1e-5)) == (distance == "kl")


def test_sample_weights_select_samples():
    s, t = _pair(2)
    per = (s - t).pow(2).flatten(1).mean(1)
    w = torch.tensor([0.0, 1.0])
    assert torch.allclose(bev_distance(s, t, "mse", sample_weight=w), per[1])
    assert float(bev_distance(s, t, "mse", sample_weight=torch.zeros(2)).detach()) == 0.0


def test_module_applies_the_weight_and_validates():
    s, t = _pair(3)
    assert torch.allclose(DBEVC("mse", weight=5.0)(s, t), 5 * F.mse_loss(s, t))
    assert sum(p.numel() for p in DBEVC().parameters()) == 0
    with pytest.raises(ValueError, match="unknown distance"):
        DBEVC("cos")
    with pytest.raises(ValueError, match="weight"):
        DBEVC(weight=-1.0)
    with pytest.raises(ValueError, match="shape"):
        bev_distance(s, t[:, :2])
    with pytest.raises(ValueError, match="shape"):
        bev_distance(s[0], t[0])
    with pytest.raises(ValueError, match="sample_weight"):
        bev_distance(s, t, sample_weight=torch.ones(3))
    with pytest.raises(ValueError, match="tau"):
        bev_distance(s, t, "kl", tau=0.0)
