"""Device and dtype correctness by construction: float64 and bfloat16 on CPU, and the meta device.

No GPU is needed: a tensor created without its inputs' dtype shows up as a dtype error in float64 or
bfloat16, and one created without their device shows up on the ``meta`` device (everything else is there).
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from safemap_geo.deploy.graph import MapExportGraph
from safemap_geo.models.losses import MapCriterion
from safemap_geo.models.targets import build_targets


def _batch(dtype=torch.float32, device="cpu"):
    images = torch.rand(2, 6, 3, 32, 96, generator=torch.Generator().manual_seed(0)).to(
        device=device, dtype=dtype
    )
    mask = torch.ones(2, 6, dtype=torch.bool, device=device)
    mask[0, 1] = False
    return images, mask


def _loss(model, out, grid):
    """The training loss (Hungarian matching included) of ``out`` against two samples of GT vectors."""
    pts = [np.array([[-10.0, -5.0], [10.0, -5.0]]), np.array([[0.0, 3.0], [20.0, 4.0]])]
    targets = build_targets(
        [pts, pts[:1]], [torch.tensor([0, 2]), torch.tensor([1])], grid, num_pts=model.num_pts
    )
    return MapCriterion(num_classes=3, grid=grid)(out, targets)["loss"]


@pytest.mark.parametrize("kind", ["baseline", "safemap"])
def test_float64_forward_backward(tiny_model, grid, kind):
    model = tiny_model(kind).double().train()
    images, mask = _batch(torch.float64)
    out = model(images, mask)
    assert out["pred_logits"].dtype == torch.float64 and out["bev"].dtype == torch.float64
    loss = _loss(model, out, grid)
    assert loss.dtype == torch.float64
    loss.backward()
    grads = [p.grad for p in model.parameters() if p.grad is not None]
    assert grads and all(g.dtype == torch.float64 and torch.isfinite(g).all() for g in grads)


@pytest.mark.parametrize("kind", ["baseline", "safemap"])
def test_bfloat16_autocast_forward_backward(tiny_model, grid, kind):
    """What ``trainer=gpu`` (bf16-mixed) does: float32 weights, bfloat16 autocast, in training and
    inference."""
    model = tiny_model(kind).train()
    images, mask = _batch()
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = model(images, mask)
    assert out["pred_logits"].dtype == torch.bfloat16
    loss = _loss(model, out, grid)
    assert torch.isfinite(loss)
    loss.backward()
    assert all(torch.isfinite(p.grad).all() for p in model.parameters() if p.grad is not None)
    model.eval()
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        pred = model(images, mask)
    with torch.no_grad():
        ref = model(images, mask)
    assert (pred["pred_points"].float() - ref["pred_points"]).abs().max() < 0.05  # bf16 rounding only


@pytest.mark.parametrize("kind", ["baseline", "safemap"])
def test_bfloat16_weights_forward_backward(tiny_model, kind):
    model = tiny_model(kind).to(torch.bfloat16).train()
    images, mask = _batch(torch.bfloat16)
    out = model(images, mask)
    assert out["pred_points"].dtype == torch.bfloat16
    (out["pred_points"].float().sum() + sum(v.float() for v in out["aux_losses"].values())).backward()
    model.eval()
    with torch.no_grad():
        assert model(images, mask)["pred_logits"].dtype == torch.bfloat16


@pytest.mark.parametrize("kind", ["baseline", "safemap"])
def test_meta_device_forward(tiny_model, kind, monkeypatch):
    """Model and batch on ``meta``: any tensor made without its inputs' device fails here.

    The eager ``forward`` checks its inputs (NaN / inf, a view per sample) and G-PVR picks panorama layouts
    from the mask, which need values on the host; what runs on every device without them is the static
    inference graph (backbone, lifting, G-PVR, decoder) and the eager stages that take no decision on values.
    The graph's gather of the present views has a data-dependent size (``torch.nonzero``), which ``meta``
    cannot give: here the CNN runs on every view, as the graph's naive-masking path does (the gather itself
    is checked against eager on the CPU by the export parity tests).
    """
    from safemap_geo.deploy import graph as graph_module

    monkeypatch.setattr(graph_module, "available_pv", lambda m, images, mask: m.extract_pv(images, mask))
    model = tiny_model(kind).eval()
    graph = MapExportGraph(model).to("meta")  # the model moves with it
    images, mask = _batch(device="meta")
    logits, points = graph(images, mask)
    assert logits.device.type == "meta" and tuple(points.shape) == (2, 4, 5, 2)
    meta_model = graph.model
    pv = meta_model.extract_pv(images, mask)
    hb, wb = graph.lifter.shape
    out = meta_model.decode(
        meta_model.bev_encoder.encode(
            torch.zeros(2, 16, hb, wb, device="meta"), torch.zeros(2, hb, wb, device="meta")
        )
    )
    assert pv.device.type == "meta" and out["pred_points"].device.type == "meta"
