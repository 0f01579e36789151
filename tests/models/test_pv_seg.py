"""The perspective-view segmentation head (MapTRLite / SafeMap ``pv_seg``) and its loss (MapCriterion)."""

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from safemap_geo.deploy.graph import MapExportGraph
from safemap_geo.models import MapCriterion, build_targets
from safemap_geo.models.baseline_state import load_baseline_state


def _batch(rig, b=2, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.rand(b, len(rig), 3, *rig.image_size, generator=g)


def _targets(grid, pv_seg):
    gt = [[np.array([[-20.0, 3.0], [20.0, 3.0]])] for _ in range(pv_seg.shape[0])]
    labels = [torch.tensor([0]) for _ in range(pv_seg.shape[0])]
    targets = build_targets(gt, labels, grid, num_pts=5)
    for t, m in zip(targets, pv_seg):
        t["pv_seg"] = m
    return targets


def test_pv_seg_outputs_their_shape_and_the_view_mask(tiny_model, rig):
    model = tiny_model(pv_seg=True)
    mask = torch.tensor([[True] * 6, [False] + [True] * 5])
    out = model(_batch(rig), mask)
    assert out["pv_seg"].shape == (2, 6, 3, 2, 6)  # 32 x 96 images at stride 16
    assert torch.equal(out["pv_seg_mask"], mask)
    assert torch.allclose(model.pv_seg_head[-1].bias, torch.full((3,), -2.0))
    assert "pv_seg" not in tiny_model()(_batch(rig), mask)


def test_pv_seg_off_leaves_the_model_unchanged(tiny_model, rig):
    off, on = tiny_model(seed=3), tiny_model(seed=3, pv_seg=True)
    assert not any(k.startswith("pv_seg_head") for k in off.state_dict())
    assert set(on.state_dict()) - set(off.state_dict()) == {
        k for k in on.state_dict() if k.startswith("pv_seg_head.")
    }
    # the head is built last: the rest of the network draws the same initial weights
    assert all(torch.equal(v, on.state_dict()[k]) for k, v in off.state_dict().items())
    off.eval(), on.eval()
    images = _batch(rig)
    a, b = off(images), on(images)
    assert torch.equal(a["pred_logits"], b["pred_logits"]) and torch.equal(a["pred_points"], b["pred_points"])


def test_the_export_graph_returns_the_map_outputs_only(tiny_model, rig):
    model = tiny_model(pv_seg=True).eval()
    images, mask = _batch(rig), torch.ones(2, 6, dtype=torch.bool)
    outs = MapExportGraph(model)(images, mask)
    assert len(outs) == 2
    eager = model(images, mask)
    assert torch.allclose(outs[0], eager["pred_logits"], atol=1e-5)


def test_safemap_gives_pv_seg_in_training_with_missing_views(tiny_model, rig):
    model = tiny_model("safemap", pv_seg=True).train()
    mask = torch.tensor([[True] * 6, [True, False] + [True] * 4])
    out = model(_batch(rig), mask)
    assert out["pv_seg"].shape == (2, 6, 3, 2, 6) and torch.equal(out["pv_seg_mask"], mask)
    out["pv_seg"].sum().backward()
    assert model.pv_seg_head[0].weight.grad is not None
    model.eval()
    with torch.no_grad():
        assert model(_batch(rig), mask)["pv_seg"].shape == (2, 6, 3, 2, 6)


def test_a_baseline_without_the_head_loads_into_safemap_with_it(tiny_model):
    base = tiny_model()
    safemap = tiny_model("safemap", pv_seg=True)
    keys = load_baseline_state(safemap, base.state_dict(), prefix="")
    assert any(k.startswith("pv_seg_head.") for k in keys["missing"])


def test_pv_seg_loss_is_bce_over_the_available_views(grid):
    torch.manual_seed(0)
    logits = torch.randn(2, 3, 3, 4, 5)
    target = (torch.rand(2, 3, 3, 4, 5) > 0.8).float()
    mask = torch.tensor([[True, False, True], [True, True, True]])
    outputs = {
        "pred_logits": torch.zeros(2, 4, 3),
        "pred_points": torch.rand(2, 4, 5, 2),
        "pv_seg": logits,
        "pv_seg_mask": mask,
    }
    crit = MapCriterion(grid=grid, weight_pv_seg=2.0, pv_seg_pos_weight=3.0)
    losses = crit(outputs, _targets(grid, target))
    expected = F.binary_cross_entropy_with_logits(logits[mask], target[mask], pos_weight=torch.tensor(3.0))
    assert torch.allclose(losses["loss_pv_seg"], 2.0 * expected)
    assert "loss_pv_seg" not in MapCriterion(grid=grid)(outputs, _targets(grid, target))
    # the masked view's logits do not matter
    outputs["pv_seg"] = logits.clone()
    outputs["pv_seg"][0, 1] = 50.0
    assert torch.allclose(crit(outputs, _targets(grid, target))["loss_pv_seg"], 2.0 * expected)
    outputs["pv_seg_mask"] = torch.ones_like(mask)
    assert crit(outputs, _targets(grid, target))["loss_pv_seg"] > 2.0 * expected + 1.0


def test_pv_seg_loss_falls_as_the_logits_match_the_target(grid):
    target = torch.zeros(1, 2, 3, 4, 5)
    target[0, :, 1, 2] = 1.0
    crit = MapCriterion(grid=grid, weight_pv_seg=1.0)
    base = {"pred_logits": torch.zeros(1, 4, 3), "pred_points": torch.rand(1, 4, 5, 2)}
    good = crit({**base, "pv_seg": 8 * (2 * target - 1)}, _targets(grid, target))["loss_pv_seg"]
    bad = crit({**base, "pv_seg": -8 * (2 * target - 1)}, _targets(grid, target))["loss_pv_seg"]
    assert good < 1e-3 < 1.0 < bad


def test_pv_seg_loss_names_what_is_missing(grid):
    crit = MapCriterion(grid=grid, weight_pv_seg=2.0)
    outputs = {"pred_logits": torch.zeros(1, 4, 3), "pred_points": torch.rand(1, 4, 5, 2)}
    target = torch.zeros(1, 6, 3, 2, 6)
    with pytest.raises(ValueError, match="gives no 'pv_seg'.*pv_seg=True"):
        crit(outputs, _targets(grid, target))
    outputs["pv_seg"] = torch.zeros(1, 6, 3, 2, 6)
    with pytest.raises(ValueError, match="targets have no 'pv_seg'"):
        crit(outputs, build_targets([[]], [torch.zeros(0, dtype=torch.long)], grid, num_pts=5))
    with pytest.raises(ValueError, match="do not match pv_seg"):
        crit(outputs, _targets(grid, torch.zeros(1, 6, 3, 4, 6)))
