"""Tests of safemap_geo.deploy.graph: the static-shape inference graph equals the eager models."""

from __future__ import annotations

import pytest
import torch

from safemap_geo.deploy.graph import DenseGPVR, DenseLifter, MapExportGraph, available_pv, csr_to_padded

MASKS = {0: [], 1: [0], 2: [1, 4], 3: [0, 2, 3]}


def _perturbed(model):
    """Random non-trivial weights everywhere (zero-initialised offsets and weights would hide layout bugs)."""
    torch.manual_seed(1)
    with torch.no_grad():
        for p in model.parameters():
            p.add_(torch.randn_like(p) * 0.2)
    return model.eval()


def _mask(b, missing):
    m = torch.ones(b, 6, dtype=torch.bool)
    m[0, missing] = False
    if missing:
        m[-1, missing[-1]] = False  # another sample with one of them only
    return m


def test_csr_to_padded_equals_the_product():
    dense = torch.tensor([[0.0, 2.0, 0.0, 1.0], [0.0, 0.0, 0.0, 0.0], [3.0, 0.0, 0.0, 0.0]])
    index, weight = csr_to_padded(dense.to_sparse_csr())
    x = torch.tensor([1.0, 10.0, 100.0, 1000.0])
    assert index.shape == (3, 2)
    assert torch.equal((weight * x[index]).sum(-1), dense @ x)
    with pytest.raises(ValueError, match="more than width"):
        csr_to_padded(dense.to_sparse_csr(), width=1)


def test_available_pv_runs_the_cnn_on_the_available_views_only(tiny_model):
    model = _perturbed(tiny_model("baseline"))
    images = torch.rand(3, 6, 3, 32, 96, generator=torch.Generator().manual_seed(0))
    mask = _mask(3, [0, 2, 3])
    mask[1, 1:] = False  # a sample with one view
    calls = []
    hook = model.backbone.register_forward_hook(lambda m, i, o: calls.append(i[0].shape[0]))
    with torch.no_grad():
        pv = available_pv(model, images, mask)
        hook.remove()
        full = model.extract_pv(images)
    assert calls == [int(mask.sum())]  # one CNN batch of the available views
    assert torch.allclose(pv[mask], full[mask], atol=1e-5)
    assert not pv[~mask].any() and full[~mask].abs().sum() > 0  # missing slots zero, not a zero image's


@pytest.mark.parametrize("stack", [True, False])
def test_dense_lifter_equals_the_sparse_lifter(tiny_model, stack):
    model = _perturbed(tiny_model("baseline", stack_heights=stack))
    enc = model.bev_encoder
    pv = torch.randn(3, 6, 16, 2, 6)
    dense = DenseLifter(enc.lifter, (2, 6))
    for missing in MASKS.values():
        mask = _mask(3, missing)
        bev, cov = enc.lift(pv, mask)
        bev_d, cov_d = dense(enc.project_pv(pv), mask.float())
        assert torch.allclose(bev, bev_d, atol=1e-5) and torch.equal(cov, cov_d)


@pytest.mark.parametrize("sampler", ["image", "ray", "uniform", "mean"])
def test_dense_gpvr_equals_eager_gpvr(tiny_model, sampler):
    model = _perturbed(tiny_model("safemap", gpvr={"sampler": sampler}))
    dense = DenseGPVR(model.gpvr, max_missing=3)
    pv = torch.randn(3, 6, 16, 2, 6)
    with torch.no_grad():
        for missing in MASKS.values():
            mask = _mask(3, missing)
            eager = model.gpvr(pv, mask).pv
            out = dense(pv, mask)
            assert torch.allclose(eager, out, atol=1e-5), (sampler, missing, (eager - out).abs().max())
            if missing:  # the reconstruction is not the input: the comparison is not vacuous
                assert not torch.allclose(out[0, missing[0]], pv[0, missing[0]])


@pytest.mark.parametrize("kind", ["baseline", "safemap", "naive", "safemap:gate", "safemap:observed"])
def test_graph_equals_the_eager_model(tiny_model, kind):
    naive = kind == "naive"  # the black images' features lifted like real views
    kind, _, lift = kind.partition(":")  # SafeMap's reconstruction lifted as its own evidence (gpvr.lift)
    if naive:
        model, kind = tiny_model("baseline", masking_style="naive"), "baseline"
    else:
        model = tiny_model(kind, gpvr={"lift": lift} if lift else None)
    model = _perturbed(model)
    graph = MapExportGraph(model)
    assert graph.kind == kind
    images = torch.rand(3, 6, 3, 32, 96, generator=torch.Generator().manual_seed(0))
    outs = []
    with torch.no_grad():
        for missing in MASKS.values():
            mask = _mask(3, missing)
            eager = model(images, mask)
            logits, points = graph(images, mask)
            assert torch.allclose(eager["pred_logits"], logits, atol=1e-5)
            assert torch.allclose(eager["pred_points"], points, atol=1e-5)
            outs.append(logits)
    assert not torch.allclose(outs[0][0], outs[2][0])  # the mask changes the outputs


def test_graph_options_are_checked(tiny_model):
    model = tiny_model("safemap")
    with pytest.raises(ValueError, match="max_missing"):
        MapExportGraph(model, max_missing=6)
    with pytest.raises(ValueError, match="MapTRLite or SafeMap"):
        MapExportGraph(torch.nn.Linear(2, 2))
    assert MapExportGraph(model, max_missing=1).gpvr.index.shape[0] == 1 + 6  # one layout per missing camera
