"""G-PVR's inference caches are dropped explicitly: every way the parameters or the sampler's draws can change
between two inferences is followed by a result equal to a freshly built model's."""

from __future__ import annotations

import copy
import pickle

import pytest
import torch
from torch import nn

from safemap_geo.geometry import CameraRig
from safemap_geo.models.gpvr import GPVR

C, H, W = 16, 2, 6
KWARGS = {"num_points": 4, "num_heads": 2, "num_blocks": 1}


def _inputs(rig: CameraRig, dtype: torch.dtype = torch.float32) -> tuple[torch.Tensor, torch.Tensor]:
    gen = torch.Generator().manual_seed(1)
    pv = torch.randn(2, len(rig), C, H, W, generator=gen, dtype=dtype)
    mask = torch.ones(2, len(rig), dtype=torch.bool)
    mask[0, 0] = mask[1, 3] = False
    return pv, mask


def _model(rig: CameraRig, sampler: str, seed: int) -> GPVR:
    torch.manual_seed(seed)
    return GPVR(rig, C, (H, W), sampler=sampler, seed=seed, **KWARGS).eval()


def _fresh(g: GPVR, rig: CameraRig, sampler: str) -> GPVR:
    """A newly built model holding g's current parameters and draws (so nothing cached)."""
    fresh = _model(rig, sampler, seed=123)
    fresh.load_state_dict(g.state_dict())
    return fresh.to(dtype=g.query.dtype).eval()


@torch.no_grad()
def _infer(g: nn.Module, pv: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    return g(pv, mask).features.clone()


def _assert_same(a: torch.Tensor, b: torch.Tensor) -> None:
    torch.testing.assert_close(a, b, rtol=0, atol=1e-6)


@pytest.mark.parametrize("sampler", ["image", "ray"])
@pytest.mark.parametrize("through_parent", [False, True], ids=["gpvr", "parent"])
def test_load_state_dict_in_eval_mode_is_seen_by_the_next_inference(rig, sampler, through_parent):
    """Parameters and draws of another model loaded in eval mode (into G-PVR or into a model holding it): the
    next inference is the other model's, not the cached plan of the old parameters."""
    pv, mask = _inputs(rig)
    g, other = _model(rig, sampler, seed=0), _model(rig, sampler, seed=1)
    before = _infer(g, pv, mask)  # fills the caches
    expected = _infer(other, pv, mask)
    assert not torch.allclose(before, expected, atol=1e-4)  # the two models differ
    if through_parent:
        nn.ModuleDict({"gpvr": g}).load_state_dict(nn.ModuleDict({"gpvr": other}).state_dict())
    else:
        g.load_state_dict(other.state_dict())
    assert not g.training
    _assert_same(_infer(g, pv, mask), expected)


@pytest.mark.parametrize("sampler", ["image", "uniform"])
def test_mode_switch_drops_the_cached_plans(rig, sampler):
    """Parameters moved in training mode (here by hand, as an optimiser would) are seen after ``eval()``."""
    pv, mask = _inputs(rig)
    g = _model(rig, sampler, seed=0)
    before = _infer(g, pv, mask)
    g.train()
    with torch.no_grad():
        g.query.add_(0.5)
        g.attention.sampling_offsets.bias.add_(0.3)
    g.eval()
    after = _infer(g, pv, mask)
    assert not torch.allclose(before, after, atol=1e-4)
    _assert_same(after, _infer(_fresh(g, rig, sampler), pv, mask))


def test_training_mode_recomputes_the_plan_at_every_call(rig):
    """In training mode nothing parameter-derived is kept: a no-autograd forward after an in-place update (no
    mode switch, no clear_cache) sees the update."""
    pv, mask = _inputs(rig)
    g = _model(rig, "image", seed=0).train()
    before = _infer(g, pv, mask)
    with torch.no_grad():
        g.attention.sampling_offsets.bias.add_(0.3)
    after = _infer(g, pv, mask)
    assert not torch.allclose(before, after, atol=1e-4)
    _assert_same(after, _infer(_fresh(g, rig, "image"), pv, mask))


def test_an_optimiser_step_in_eval_mode_is_seen(rig):
    """Test-time adaptation in eval mode: the autograd forward drops the plans before the step moves the
    parameters."""
    pv, mask = _inputs(rig)
    g = _model(rig, "ray", seed=0)
    before = _infer(g, pv, mask)
    opt = torch.optim.SGD(g.parameters(), lr=1.0)
    g(pv, mask).features.square().mean().backward()
    opt.step()
    after = _infer(g, pv, mask)
    assert not torch.allclose(before, after, atol=1e-4)
    _assert_same(after, _infer(_fresh(g, rig, "ray"), pv, mask))


@pytest.mark.parametrize("sampler", ["image", "ray"])
@pytest.mark.parametrize("edit", ["parameters", "draws"])
def test_clear_cache_after_editing_parameters_or_draws_by_hand(rig, sampler, edit):
    pv, mask = _inputs(rig)
    g = _model(rig, sampler, seed=0)
    before = _infer(g, pv, mask)
    generation = g.sampler.generation
    with torch.no_grad():
        if edit == "parameters":
            bias = g.attention.attention_weights.bias
            bias.add_(torch.randn(bias.shape, generator=torch.Generator().manual_seed(2)))
        else:
            g.sampler.u.mul_(0.5)  # the vertical draws of every reference point
    g.clear_cache()
    assert g.sampler.generation > generation
    after = _infer(g, pv, mask)
    assert not torch.allclose(before, after, atol=1e-4)
    _assert_same(after, _infer(_fresh(g, rig, sampler), pv, mask))


def test_sampler_generation_follows_redraws_and_loads(rig):
    g = _model(rig, "ray", seed=0)
    start = g.sampler.generation
    g.sampler.resample()
    assert g.sampler.generation == start + 1
    g.sampler.load_state_dict(_model(rig, "ray", seed=1).sampler.state_dict())
    assert g.sampler.generation > start + 1


def test_dtype_conversion_never_serves_a_plan_of_another_dtype(rig):
    pv, mask = _inputs(rig)
    g = _model(rig, "image", seed=0)
    _infer(g, pv, mask)
    g.double()
    out = _infer(g, pv.double(), mask)
    assert out.dtype == torch.float64
    _assert_same(out, _infer(_fresh(g, rig, "image"), pv.double(), mask))


def test_eval_mode_inference_reuses_one_plan(rig, monkeypatch):
    """The cache does its job: repeated inferences of one layout combination build the plan once."""
    pv, mask = _inputs(rig)
    g = _model(rig, "image", seed=0)
    calls = []
    plan = g.attention.sampling_plan
    monkeypatch.setattr(g.attention, "sampling_plan", lambda *a, **k: calls.append(1) or plan(*a, **k))
    first = _infer(g, pv, mask)
    _assert_same(_infer(g, pv, mask), first)
    with torch.inference_mode():
        g(pv, mask)
    assert len(calls) == 2  # once without autograd, once under inference mode (its tensors stay apart)
    g.eval()
    _infer(g, pv, mask)
    assert len(calls) == 3  # a mode switch rebuilds it


@pytest.mark.parametrize("how", ["deepcopy", "pickle"])
def test_a_used_model_copies_without_its_caches(rig, how):
    """A model that has run inference (sparse plans cached) deep-copies and pickles; the copy recomputes."""
    pv, mask = _inputs(rig)
    g = _model(rig, "ray", seed=0)
    expected = _infer(g, pv, mask)
    twin = copy.deepcopy(g) if how == "deepcopy" else pickle.loads(pickle.dumps(g))
    _assert_same(_infer(twin, pv, mask), expected)
    twin.load_state_dict(_model(rig, "ray", seed=1).state_dict())  # the copy's hooks act on the copy
    _assert_same(_infer(g, pv, mask), expected)
    assert not torch.allclose(_infer(twin, pv, mask), expected, atol=1e-4)
