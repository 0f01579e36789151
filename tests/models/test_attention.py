"""Tests of safemap_geo.models.attention."""

from __future__ import annotations

import pytest
import torch

from safemap_geo.models.attention import DeformableAttention, deformable_sample, sampling_operator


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


def test_sampling_operator_equals_deformable_sample_on_the_pixels_it_reads():
    """The sparse operator of a plan reproduces grid_sample's bilinear taps (align_corners=False), including
    points on the borders and outside the raster (zero padding), and lists only the pixels some tap reads."""
    torch.manual_seed(0)
    b, q, m, k, d, h, w = 2, 5, 3, 4, 6, 7, 9
    value = torch.randn(b, m, d, h, w)
    loc = torch.empty(b, q, m, k, 2).uniform_(-1.2, 1.2)  # some points outside
    loc[0, 0, 0, 0] = torch.tensor([-1.0, -1.0])  # the raster's corner: a quarter of pixel (0, 0)
    loc[1, 1, 2, 3] = torch.tensor([(3 + 0.5) / w * 2 - 1, (4 + 0.5) / h * 2 - 1])  # a pixel centre: one tap
    loc[1, 2] = 5.0  # a query whose every point is outside: reads nothing
    weights = torch.rand(b, q, m, k).softmax(-1)
    pixels, op = sampling_operator(loc, weights, (h, w))
    assert op.layout == torch.sparse_csr and op.shape == (b * q * m, m * pixels.numel())
    assert torch.equal(pixels, pixels.unique()) and int(pixels.max()) < b * h * w
    # values of the listed pixels only, head-major (M, P, D)
    flat = value.permute(1, 0, 3, 4, 2).reshape(m, b * h * w, d)[:, pixels]
    out = (op @ flat.reshape(-1, d)).reshape(b, q, m * d)
    expected = deformable_sample(value, loc, weights)
    torch.testing.assert_close(out, expected, rtol=0, atol=1e-5)
    assert torch.equal(out[1, 2], torch.zeros(m * d))
    # a pixel no point reads is not listed: changing it cannot change the result
    unread = sorted(set(range(b * h * w)) - set(pixels.tolist()))
    assert unread
    bumped = value.clone().permute(0, 3, 4, 1, 2).reshape(b * h * w, m, d)
    bumped[unread] += 100.0
    bumped = bumped.reshape(b, h, w, m, d).permute(0, 3, 4, 1, 2)
    torch.testing.assert_close(deformable_sample(bumped, loc, weights), expected, rtol=0, atol=1e-4)


def test_attend_pixels_equals_attend_and_checks_its_values():
    torch.manual_seed(0)
    attn = DeformableAttention(16, num_heads=4, num_points=3, value_dim=8).eval()
    with torch.no_grad():
        attn.sampling_offsets.weight.normal_(0, 1.0)  # learnt-looking offsets
        attn.attention_weights.weight.normal_(0, 1.0)
    query, ref = torch.randn(2, 6, 16), torch.rand(2, 6, 2) * 2 - 1
    value = torch.randn(2, 8, 5, 11)
    with torch.no_grad():
        loc, wts = attn.sampling_plan(query, ref, value.shape[-2:])
        pixels, op = sampling_operator(loc, wts, value.shape[-2:])
        at_pixels = value.permute(0, 2, 3, 1).reshape(-1, 8)[pixels]  # (P, Cv)
        torch.testing.assert_close(
            attn.attend_pixels(at_pixels, op, 2), attn(query, ref, value), rtol=0, atol=1e-5
        )
        with pytest.raises(ValueError, match="attend_pixels: values must have shape"):
            attn.attend_pixels(at_pixels[:-1], op, 2)
