"""Tests of safemap_geo.models.gpvr."""

from __future__ import annotations

import pytest
import torch

from safemap_geo.geometry import pixel_rays
from safemap_geo.models.attention import MAEBlock
from safemap_geo.models.gpvr import GPVR

C, H, W = 16, 2, 6


def _mask(b: int, n: int, missing: dict[int, list[int]]) -> torch.Tensor:
    m = torch.ones(b, n, dtype=torch.bool)
    for i, cams in missing.items():
        m[i, cams] = False
    return m


@pytest.mark.parametrize("sampler", ["image", "ray", "uniform", "mean"])
def test_shapes_slots_and_gradients(rig, sampler):
    torch.manual_seed(0)
    g = GPVR(rig, C, (H, W), sampler=sampler, num_points=4, num_heads=2, num_blocks=1)
    pv = torch.randn(3, 6, C, H, W, requires_grad=True)
    mask = _mask(3, 6, {0: [0], 2: [3, 4]})
    rec = g(pv, mask)
    assert rec.pv.shape == pv.shape and rec.features.shape == (3, C, H, W)
    assert rec.batch.tolist() == [0, 2, 2] and rec.camera.tolist() == [0, 3, 4]
    # available slots pass through unchanged, missing slots hold the reconstructions
    assert torch.equal(rec.pv[mask], pv[mask])
    assert torch.equal(rec.pv[rec.batch, rec.camera], rec.features)
    assert torch.isfinite(rec.features).all()
    rec.features.square().sum().backward()
    # no gradient reaches (so nothing is read from) the missing slots; the available ones are read
    assert pv.grad[~mask].abs().sum() == 0
    assert pv.grad[0][mask[0]].abs().sum() > 0 and pv.grad[2][mask[2]].abs().sum() > 0
    assert pv.grad[1].abs().sum() == 0  # a complete sample is not touched
    if sampler == "mean":
        assert sum(p.numel() for p in g.parameters()) == 0
        assert torch.allclose(rec.features[0], pv[0, 1:].mean(0))
    else:
        assert all(p.grad is not None for p in g.parameters() if p.requires_grad)


def test_reconstruction_ignores_the_missing_views_content(rig):
    torch.manual_seed(1)
    g = GPVR(rig, C, (H, W), sampler="ray", num_points=4, num_heads=2, num_blocks=1).eval()
    pv = torch.randn(2, 6, C, H, W)
    mask = _mask(2, 6, {0: [2], 1: [0, 5]})
    a = g(pv, mask)
    pv2 = pv.clone()
    pv2[~mask] = torch.randn_like(pv2[~mask]) * 100
    b = g(pv2, mask)
    assert torch.equal(a.features, b.features)


def test_samples_are_reconstructed_independently_of_the_batch(rig):
    torch.manual_seed(2)
    g = GPVR(rig, C, (H, W), sampler="image", num_points=4, num_heads=2, num_blocks=2).eval()
    pv = torch.randn(3, 6, C, H, W)
    mask = _mask(3, 6, {0: [1], 1: [0, 2], 2: [3]})  # widths 5w, 4w, 5w: jobs regrouped by width
    batched = g(pv, mask).pv
    for i in range(3):
        alone = g(pv[i : i + 1], mask[i : i + 1]).pv
        assert torch.allclose(batched[i], alone[0], atol=1e-5)


def test_nothing_missing_returns_the_input(rig):
    g = GPVR(rig, C, (H, W), sampler="image", num_heads=2)
    pv = torch.randn(2, 6, C, H, W)
    for mask in (None, torch.ones(2, 6, dtype=torch.bool)):
        rec = g(pv, mask)
        assert rec.pv is pv and rec.features.shape == (0, C, H, W)


def test_inference_is_deterministic_and_resample_only_in_training(rig):
    torch.manual_seed(3)
    g = GPVR(rig, C, (H, W), sampler="image", num_points=4, num_heads=2, resample=True)
    pv = torch.randn(1, 6, C, H, W)
    mask = _mask(1, 6, {0: [0]})
    g.eval()
    z = g.sampler.z.clone()
    first = g(pv, mask).features
    assert torch.equal(first, g(pv, mask).features) and torch.equal(z, g.sampler.z)
    g.train()
    g(pv, mask)
    assert not torch.equal(z, g.sampler.z)  # redrawn each training step


def test_query_encodes_the_missing_cameras_rays(rig):
    g = GPVR(rig, C, (H, W), sampler="image", num_heads=2)
    expected = pixel_rays(rig, H, W).reshape(6, H * W, 3).float()
    assert torch.allclose(g.rays, expected)
    assert "rays" not in g.state_dict()  # derived from the rig, not stored


def test_short_training_run_reduces_the_reconstruction_loss(rig):
    # features are a per-sample scale times a fixed function of the viewing direction: the missing view is
    # predictable from the panorama (the scale) and the query's ray encoding (the pattern)
    torch.manual_seed(0)
    proj = torch.randn(3, C)
    rays = pixel_rays(rig, H, W).float()  # (6, H, W, 3)
    pattern = torch.sin(rays @ proj).permute(0, 3, 1, 2)  # (6, C, H, W)
    g = GPVR(rig, C, (H, W), sampler="image", num_points=4, num_heads=2, num_blocks=1)
    opt = torch.optim.Adam(g.parameters(), lr=1e-2)
    gen = torch.Generator().manual_seed(0)
    losses = []
    for _ in range(40):
        scale = torch.rand(8, 1, 1, 1, 1, generator=gen) * 2 + 0.5
        pv = scale * pattern[None]
        cams = torch.randint(0, 6, (8,), generator=gen)
        mask = torch.ones(8, 6, dtype=torch.bool)
        mask[torch.arange(8), cams] = False
        rec = g(pv, mask)
        loss = torch.nn.functional.mse_loss(rec.features, pv[rec.batch, rec.camera].detach())
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    first, last = sum(losses[:5]) / 5, sum(losses[-5:]) / 5
    assert last < 0.25 * first, (first, last)


def test_view_mask_and_sampler_errors(rig):
    gpvr = GPVR(rig, C, (H, W))
    with pytest.raises(ValueError, match="shape"):
        gpvr(torch.zeros(2, 6, C, H, W), torch.ones(2, 5, dtype=torch.bool))
    with pytest.raises(ValueError, match="at least one available view"):
        gpvr(torch.zeros(1, 6, C, H, W), torch.zeros(1, 6, dtype=torch.bool))
    with pytest.raises(ValueError, match="unknown sampler"):
        GPVR(rig, C, (H, W), sampler="gauss")
    with pytest.raises(ValueError, match="divisible"):
        GPVR(rig, 10, (H, W), num_heads=4)
    with pytest.raises(ValueError, match="feature_size"):
        GPVR(rig, C, (H,))
    g = GPVR(rig, C, (H, W), num_heads=2)
    with pytest.raises(ValueError, match="pv must have shape"):
        g(torch.zeros(1, 6, C, H, W + 1), None)
    with pytest.raises(ValueError, match="pv must have shape"):
        g(torch.zeros(6, C, H, W), None)


def test_mae_block_is_a_pre_norm_residual_self_attention_block():
    torch.manual_seed(0)
    block = MAEBlock(C, num_heads=2, mlp_ratio=2.0).eval()
    x = torch.randn(3, 7, C)
    y = block(x)
    assert y.shape == x.shape and not torch.allclose(y, x)
    # tokens interact (self-attention): changing one token changes the others' outputs
    x2 = x.clone()
    x2[:, 0] = torch.randn(3, C)  # (a constant shift would vanish in the LayerNorm)
    assert not torch.allclose(block(x2)[:, 1:], y[:, 1:])
    # with both residual branches' output layers zeroed the block is the identity
    for lin in (block.proj, block.mlp[2]):
        torch.nn.init.zeros_(lin.weight)
        torch.nn.init.zeros_(lin.bias)
    assert torch.equal(block(x), x)
    with pytest.raises(ValueError, match="divisible"):
        MAEBlock(10, num_heads=4)


def test_cached_static_inputs_follow_resampled_draws_and_survive_inference_mode(rig):
    """The per-layout cache (panorama index, reference points) never serves stale draws, and an entry made
    under inference mode is never reused by a training forward (whose backward must save the index)."""
    torch.manual_seed(0)
    g = GPVR(rig, C, (H, W), sampler="image", num_points=4, num_heads=2, num_blocks=1, resample=True)
    pv = torch.randn(2, len(rig), C, H, W)
    mask = torch.ones(2, len(rig), dtype=torch.bool)
    mask[0, 0] = mask[1, 3] = False
    g.eval()
    with torch.inference_mode():
        before = g(pv, mask).features.clone()
    key = [g.layout_key(0, [1, 2, 3, 4, 5]), g.layout_key(3, [0, 1, 2, 4, 5])]
    g.sampler.resample()  # new draws in place
    _, _, ref = g._static_inputs(key, [g.layout(*k) for k in key], pv)
    fresh = torch.stack([g.sampler(g.layout(*k), H) for k in key]) * 2 - 1
    assert torch.equal(ref, fresh)
    with torch.inference_mode():
        after = g(pv, mask).features
    assert not torch.allclose(before, after)
    g.train()
    pv_grad = pv.clone().requires_grad_()
    g(pv_grad, mask).features.square().sum().backward()  # would fail on an inference-mode index
    assert pv_grad.grad is not None and torch.isfinite(pv_grad.grad).all()


@pytest.mark.parametrize("sampler", ["image", "ray", "uniform"])
def test_inference_plan_cache_matches_autograd_path_and_follows_parameter_updates(rig, sampler):
    """Without autograd the query-only plan is cached (pixels read + sparse sampling operator): the result
    equals the recomputed (autograd, grid_sample) one, and an optimiser step, a hand edit followed by
    ``clear_cache`` or a checkpoint load is seen by the next inference (each alone:
    tests/models/test_gpvr_cache.py)."""
    torch.manual_seed(0)
    g = GPVR(rig, C, (H, W), sampler=sampler, num_points=4, num_heads=2, num_blocks=1).eval()
    pv = torch.randn(2, len(rig), C, H, W)
    mask = torch.ones(2, len(rig), dtype=torch.bool)
    mask[0, 0] = mask[1, 3] = False
    with torch.inference_mode():
        cached = g(pv, mask).features.clone()
        again = g(pv, mask).features
    assert len(g._plans) == 1
    assert torch.equal(cached, again)
    torch.testing.assert_close(g(pv, mask).features.detach(), cached, rtol=0, atol=1e-5)  # autograd: no cache
    opt = torch.optim.SGD(g.parameters(), lr=1.0)
    g(pv, mask).features.square().mean().backward()
    opt.step()  # moves the query map, the ray encoding and the offset / weight predictors in place
    with torch.inference_mode():
        stepped = g(pv, mask).features
    torch.testing.assert_close(stepped, g(pv, mask).features.detach(), rtol=0, atol=1e-5)
    assert not torch.allclose(stepped, cached, atol=1e-4)
    state = {k: v.clone() for k, v in g.state_dict().items()}
    with torch.no_grad():
        g.attention.sampling_offsets.bias.add_(0.5)  # only a plan parameter moves
        g.clear_cache()  # an edit by hand is announced
        shifted = g(pv, mask).features
    torch.testing.assert_close(shifted, g(pv, mask).features.detach(), rtol=0, atol=1e-5)
    assert not torch.allclose(shifted, stepped, atol=1e-4)
    g.load_state_dict(state)
    with torch.no_grad():
        torch.testing.assert_close(g(pv, mask).features, stepped, rtol=0, atol=1e-5)
