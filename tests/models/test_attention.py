"""Tests of safemap_geo.models.attention."""

from __future__ import annotations

import pytest
import torch

from safemap_geo.models.attention import DeformableAttention, deformable_sample


def test_deformable_sample_reads_the_pixel_at_its_grid_sample_coordinate():
    # value with a distinctive pixel; a location at that pixel's centre reads exactly it
    b, m, d, h, w = 1, 2, 3, 5, 7
    value = torch.zeros(b, m, d, h, w)
    value[0, 1, :, 2, 5] = torch.tensor([1.0, 2.0, 3.0])
    u, v = 5, 2
    g = torch.tensor([(u + 0.5) / w * 2 - 1, (v + 0.5) / h * 2 - 1])
    loc = g.expand(b, 1, m, 2, 2).clone()
    loc[..., 1, :] = 5.0  # second point far outside: reads zeros
    weights = torch.tensor([0.75, 0.25]).expand(b, 1, m, 2)
    out = deformable_sample(value, loc, weights)
    assert out.shape == (b, 1, m * d)
    assert torch.allclose(out[0, 0], torch.tensor([0, 0, 0, 0.75, 1.5, 2.25]))


def test_shapes_gradients_and_per_point_references():
    torch.manual_seed(0)
    attn = DeformableAttention(32, num_heads=4, num_points=3, value_dim=16)
    q = torch.randn(2, 7, 32, requires_grad=True)
    value = torch.randn(2, 16, 9, 11, requires_grad=True)
    ref = torch.rand(2, 7, 2) * 2 - 1
    out = attn(q, ref, value, query_pos=torch.randn(2, 7, 32))
    assert out.shape == (2, 7, 32)
    out.square().sum().backward()
    assert q.grad is not None and value.grad.abs().sum() > 0
    assert attn.sampling_offsets.weight.grad.abs().sum() > 0
    # one reference per sampling point: same result when all equal the per-query one
    per_point = attn(q, ref[:, :, None].expand(2, 7, 3, 2), value)
    assert torch.allclose(per_point, attn(q, ref, value), atol=1e-6)


def test_initial_offsets_spread_heads_in_different_directions():
    attn = DeformableAttention(16, num_heads=4, num_points=2)
    off = attn.sampling_offsets.bias.reshape(4, 2, 2)
    assert torch.allclose(off[:, 1], 2 * off[:, 0])  # point k at (k + 1) pixels out
    assert len({tuple(d.tolist()) for d in off[:, 0].sign()}) == 4  # four distinct directions
    assert attn.attention_weights.weight.abs().sum() == 0


def test_output_follows_the_reference_location():
    # without value projection, a raster with one bright blob: queries referenced on it read more
    attn = DeformableAttention(8, num_heads=2, num_points=1, project_value=False, offset_scale=0.0)
    with torch.no_grad():
        torch.nn.init.eye_(attn.output_proj.weight)
    value = torch.zeros(1, 8, 10, 10)
    value[..., 2, 7] = 1.0
    g_on = torch.tensor([(7 + 0.5) / 10 * 2 - 1, (2 + 0.5) / 10 * 2 - 1])
    ref = torch.stack([g_on, -g_on])[None]
    out = attn(torch.zeros(1, 2, 8), ref, value)
    assert torch.allclose(out[0, 0], torch.ones(8)) and torch.allclose(out[0, 1], torch.zeros(8))


@pytest.mark.parametrize(
    "args, match",
    [
        (((2, 7, 31), (2, 7, 2), (2, 16, 4, 4)), "query must have shape"),
        (((2, 7, 32), (2, 7, 3), (2, 16, 4, 4)), "reference must have shape"),
        (((2, 7, 32), (2, 7, 2), (2, 15, 4, 4)), "value must have shape"),
    ],
)
def test_bad_shapes_are_rejected(args, match):
    attn = DeformableAttention(32, num_heads=4, num_points=3, value_dim=16)
    with pytest.raises(ValueError, match=match):
        attn(*(torch.zeros(s) for s in args))


def test_constructor_checks():
    with pytest.raises(ValueError, match="divisible"):
        DeformableAttention(30, num_heads=4)
    with pytest.raises(ValueError, match="project_value=False"):
        DeformableAttention(32, value_dim=16, project_value=False)


def test_a_shared_query_broadcasts_over_the_batch():
    torch.manual_seed(0)
    attn = DeformableAttention(16, num_heads=2, num_points=3)
    torch.nn.init.normal_(attn.sampling_offsets.weight, std=0.5)
    q, ref = torch.randn(1, 5, 16), torch.rand(1, 5, 2) * 2 - 1
    value = torch.randn(3, 16, 6, 7)
    shared = attn(q, ref, value)
    expanded = attn(q.expand(3, -1, -1), ref.expand(3, -1, -1), value)
    assert shared.shape == (3, 5, 16) and torch.allclose(shared, expanded, atol=1e-6)


def test_softmax_last_matches_torch_softmax_values_and_gradients():
    from safemap_geo.models.attention import softmax_last

    torch.manual_seed(0)
    x = (torch.randn(3, 5, 4, 8, dtype=torch.float64) * 30).requires_grad_()  # large logits: needs the shift
    ours = softmax_last(x)
    ref = x.softmax(-1)
    assert torch.allclose(ours, ref, atol=1e-12)
    assert torch.isfinite(ours).all()
    w = torch.randn_like(ours)
    (g_ours,) = torch.autograd.grad((ours * w).sum(), x)
    (g_ref,) = torch.autograd.grad((ref * w).sum(), x)
    assert torch.allclose(g_ours, g_ref, atol=1e-12)
