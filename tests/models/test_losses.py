"""Tests of safemap_geo.models.losses."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from safemap_geo.geometry import BevGrid
from safemap_geo.models.decoder import inverse_sigmoid
from safemap_geo.models.losses import MapCriterion, sigmoid_focal_loss
from safemap_geo.models.targets import build_targets

GRID = BevGrid()
LINES = [np.array([[-20.0, 5.0], [20.0, 8.0]]), np.array([[-25.0, -10.0], [25.0, -10.0]])]


def _targets():
    return build_targets([LINES, LINES[:1]], [torch.tensor([0, 2]), torch.tensor([1])], GRID, num_pts=20)


def _outputs(targets, noise=0.0, layers=2, seed=0):
    g = torch.Generator().manual_seed(seed)
    b, q = len(targets), 5
    points = torch.rand(b, q, 20, 2, generator=g)
    logits = torch.full((b, q, 3), -6.0)
    for i, t in enumerate(targets):  # queries 0.. hold the GTs exactly (reversed, a valid permutation)
        k = t["labels"].numel()
        points[i, :k] = t["perms"][:, 1] + noise * torch.randn(k, 20, 2, generator=g)
        logits[i, torch.arange(k), t["labels"]] = 6.0
    points = points.clamp(1e-4, 1 - 1e-4)
    layer = {"pred_logits": logits, "pred_points": points}
    return {**layer, "aux_outputs": [dict(layer) for _ in range(layers - 1)], "aux_losses": {}}


def test_keys_weights_and_total():
    targets = _targets()
    crit = MapCriterion(grid=GRID)
    out = _outputs(targets, noise=0.02)
    out["aux_losses"] = {"loss_cor": torch.tensor(0.5)}
    losses = crit(out, targets)
    expected = {
        "loss_cls",
        "loss_pts",
        "loss_dir",
        "d0.loss_cls",
        "d0.loss_pts",
        "d0.loss_dir",
        "loss_cor",
        "loss",
    }
    assert set(losses) == expected
    total = sum(v for k, v in losses.items() if k != "loss")
    assert torch.isclose(losses["loss"], total)
    assert torch.isclose(losses["d0.loss_pts"], losses["loss_pts"])  # same predictions on both layers
    unweighted = MapCriterion(weight_cls=1.0, weight_pts=1.0, weight_dir=1.0, grid=GRID)(out, targets)
    for key, w in (("loss_cls", 2.0), ("loss_pts", 5.0), ("loss_dir", 0.005)):
        assert torch.isclose(losses[key], w * unweighted[key])


def test_perfect_predictions_give_near_zero_losses_and_noise_increases_them():
    targets = _targets()
    crit = MapCriterion(grid=GRID)
    perfect = crit(_outputs(targets), targets)
    assert perfect["loss_pts"] < 1e-3 and perfect["loss_dir"] < 1e-6 and perfect["loss_cls"] < 1e-3
    noisy = crit(_outputs(targets, noise=0.05), targets)
    assert noisy["loss_pts"] > 100 * perfect["loss_pts"] and noisy["loss_dir"] > 1e-4


def test_point_loss_is_mapTR_normalised():
    # one GT, one matched query offset by d in every coordinate: L1 summed over 20 x 2 coords / 1 GT
    (t,) = build_targets([LINES[:1]], [torch.tensor([0])], GRID, num_pts=20)
    d = 0.01
    pts = (t["points"] + d)[None]
    logits = torch.full((1, 1, 3), -6.0)
    losses = MapCriterion(weight_pts=1.0, grid=GRID)({"pred_logits": logits, "pred_points": pts}, [t])
    assert torch.isclose(losses["loss_pts"], torch.tensor(40 * d), rtol=1e-4)


def test_gradients_reach_points_and_logits():
    targets = _targets()
    out = _outputs(targets, noise=0.05)
    raw = inverse_sigmoid(out["pred_points"]).requires_grad_()
    logits = out["pred_logits"].clone().requires_grad_()
    out.update(pred_points=raw.sigmoid(), pred_logits=logits)
    MapCriterion(grid=GRID)(out, targets)["loss"].backward()
    assert raw.grad.abs().sum() > 0 and logits.grad.abs().sum() > 0
    # unmatched queries get no point gradient
    assert raw.grad[1, 1:].abs().sum() == 0


def test_focal_loss_matches_formula():
    logits = torch.tensor([2.0, -1.0])
    targets = torch.tensor([1.0, 0.0])
    p = logits.sigmoid()
    expected = torch.stack([-0.25 * (1 - p[0]) ** 2 * p[0].log(), -0.75 * p[1] ** 2 * (1 - p[1]).log()])
    assert torch.allclose(sigmoid_focal_loss(logits, targets), expected)


def test_segmentation_loss_needs_bev_seg_and_matching_shapes():
    targets = _targets()
    out = _outputs(targets)
    crit = MapCriterion(weight_seg=1.0, grid=GRID)
    with pytest.raises(ValueError, match="bev_seg"):
        crit(out, targets)
    out["bev_seg"] = torch.zeros(2, 3, *GRID.shape, requires_grad=True)
    losses = crit(out, targets)
    assert "loss_seg" in losses and losses["loss_seg"] > 0
    losses["loss"].backward()
    # the segmentation gradient pushes the GT line cells up (negative gradient of BCE there)
    seg = targets[0]["seg"].bool()
    assert (out["bev_seg"].grad[0][seg] < 0).all()
    out["bev_seg"] = torch.zeros(2, 3, 10, 10)
    with pytest.raises(ValueError, match="do not match"):
        crit(out, targets)


def test_batch_of_wrong_size_is_rejected():
    targets = _targets()
    with pytest.raises(ValueError, match="targets for a batch"):
        MapCriterion(grid=GRID)(_outputs(targets), targets[:1])
