"""Tests of safemap_geo.models.decoder."""

from __future__ import annotations

import math

import torch

from safemap_geo.geometry import BevGrid
from safemap_geo.models.decoder import DecoupledSelfAttention, MapDecoder, inverse_sigmoid

GRID = BevGrid(resolution=3.0)


def _decoder(**kw):
    args = dict(
        num_vec=6, num_pts=5, d_model=16, num_layers=3, num_heads=2, num_points=2, ffn_dim=32, bev_channels=8
    )
    args.update(kw)
    return MapDecoder(GRID, **args)


def test_outputs_per_layer_shapes_ranges_and_gradients():
    torch.manual_seed(0)
    dec = _decoder()
    bev = torch.randn(2, 8, *GRID.shape, requires_grad=True)
    outs = dec(bev)
    assert len(outs) == 3
    for o in outs:
        assert o["pred_logits"].shape == (2, 6, 3) and o["pred_points"].shape == (2, 6, 5, 2)
        assert ((o["pred_points"] > 0) & (o["pred_points"] < 1)).all()
    (outs[-1]["pred_points"].sum() + outs[-1]["pred_logits"].sum()).backward()
    assert bev.grad.abs().sum() > 0


def test_initialisation_prior_and_reference_points():
    dec = _decoder()
    bev = torch.zeros(1, 8, *GRID.shape)
    outs = dec(bev)
    # class prior 0.01 at init (zero-ish features give the bias)
    prior = outs[0]["pred_logits"].sigmoid().mean().item()
    assert 0.001 < prior < 0.1
    assert math.isclose(dec.cls_heads[0][-1].bias[0].item(), -math.log(99), rel_tol=1e-6)
    # the first layer's points equal the initial references (zero-initialised regression heads)
    _, _, ref = dec.queries()
    assert torch.allclose(outs[0]["pred_points"], ref, atol=1e-6)
    assert ref.std() > 0.05  # spread over the window


def test_layers_refine_from_detached_references():
    torch.manual_seed(0)
    dec = _decoder()
    for head in dec.reg_heads:
        torch.nn.init.normal_(head[-1].weight, std=0.1)
    bev = torch.randn(1, 8, *GRID.shape)
    outs = dec(bev)
    # the last layer's gradient never reaches the first layer's regression head through the reference
    outs[-1]["pred_points"].sum().backward()
    assert dec.reg_heads[0][-1].weight.grad is None or dec.reg_heads[0][-1].weight.grad.abs().sum() == 0
    assert dec.reg_heads[2][-1].weight.grad.abs().sum() > 0
    assert not torch.allclose(outs[0]["pred_points"], outs[2]["pred_points"])


def test_decoupled_self_attention_mixes_across_instances_and_points():
    torch.manual_seed(0)
    sa = DecoupledSelfAttention(8, 2).eval()
    x = torch.randn(1, 3, 4, 8)
    pos = torch.zeros_like(x)
    base = sa(x, pos)
    changed = x.clone()
    changed[0, 0, 0] += 1.0  # instance 0, point 0
    diff = (sa(changed, pos) - base).abs().sum(-1)[0]
    assert (diff > 1e-6).all()  # reaches every (instance, point) through inter- then intra-attention


def test_inverse_sigmoid_round_trip():
    x = torch.tensor([0.1, 0.5, 0.9])
    assert torch.allclose(inverse_sigmoid(x).sigmoid(), x)
    assert torch.isfinite(inverse_sigmoid(torch.tensor([0.0, 1.0]))).all()


def test_samples_are_decoded_independently():
    # the first layer runs its sample-independent part once and broadcasts: batching must not mix samples
    torch.manual_seed(0)
    dec = _decoder().eval()
    bev = torch.randn(3, 8, *GRID.shape)
    batched = dec(bev)[-1]
    for i in range(3):
        single = dec(bev[i : i + 1])[-1]
        assert torch.allclose(batched["pred_points"][i], single["pred_points"][0], atol=1e-5)
        assert torch.allclose(batched["pred_logits"][i], single["pred_logits"][0], atol=1e-5)
