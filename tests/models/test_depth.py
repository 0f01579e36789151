import logging
import math

import pytest
import torch
import torch.nn.functional as F

from safemap_geo.models import MapCriterion, build_targets
from safemap_geo.models.bev_encoder import SparseLifter
from safemap_geo.models.calibration import batch_calibration
from safemap_geo.models.depth import DEPTH_RANGE, DepthHead, depth_bin_index, depth_loss, pool_depth_target
from safemap_geo.models.depth_lift import DepthWeightedLifter

HEIGHTS = (-0.5, 0.0, 1.0)


def test_depth_bins_cover_the_range():
    lo, hi = DEPTH_RANGE
    d = torch.tensor([0.0, lo - 0.01, lo, lo + 0.99, lo + 1.0, hi - 1e-3, hi, 500.0])
    assert depth_bin_index(d, 60).tolist() == [-1, -1, 0, 0, 1, 59, -1, -1]
    assert depth_bin_index(d, 60, clamp=True).tolist() == [0, 0, 0, 0, 1, 59, 59, 59]
    assert depth_bin_index(torch.tensor([lo + 30.0]), 2).tolist() == [1]
    with pytest.raises(ValueError, match="bins"):
        depth_bin_index(d, 0)


def test_pool_depth_target_takes_the_minimum_valid_depth():
    d = torch.zeros(1, 1, 4, 4)
    d[0, 0, 0, 0], d[0, 0, 1, 1], d[0, 0, 3, 3] = 9.0, 4.0, 7.0
    out = pool_depth_target(d, (2, 2))
    assert out.tolist() == [[[[4.0, 0.0], [0.0, 7.0]]]]
    assert torch.equal(pool_depth_target(d, (4, 4)), d)
    with pytest.raises(ValueError, match="cannot be pooled"):
        pool_depth_target(d, (3, 3))
    with pytest.raises(ValueError, match="B, N, Hd, Wd"):
        pool_depth_target(d[0], (2, 2))


def test_depth_loss_is_cross_entropy_over_valid_available_pixels():
    d = 8
    depth = torch.full((2, 3, 4, 4), 10.0)
    depth[:, :, 0] = 0.0  # sky rows: ignored
    depth[1, 2] = 100.0  # beyond the range: ignored
    logits = torch.randn(2, 3, d, 2, 2, requires_grad=True)
    mask = torch.ones(2, 3, dtype=torch.bool)
    mask[0, 1] = False
    loss = depth_loss(logits, depth, mask)
    target = depth_bin_index(torch.tensor(10.0), d)
    # reference: the pooled targets are 10 m everywhere (row 0 of each 2 x 2 patch is sky), views (0, 1) and
    # (1, 2) excluded
    keep = [(0, 0), (0, 2), (1, 0), (1, 1)]
    ref = torch.stack(
        [F.cross_entropy(logits[b, n].permute(1, 2, 0).reshape(-1, d), target.repeat(4)) for b, n in keep]
    )
    torch.testing.assert_close(loss, ref.mean())
    loss.backward()
    assert logits.grad[0, 1].abs().sum() == 0 and logits.grad[0, 0].abs().sum() > 0
    # a confident right answer costs almost nothing
    good = torch.full((1, 1, d, 2, 2), -20.0)
    good[:, :, int(target)] = 20.0
    assert float(depth_loss(good, torch.full((1, 1, 2, 2), 10.0))) < 1e-6
    none = depth_loss(logits, torch.zeros(2, 3, 4, 4), mask)
    assert float(none.detach()) == 0.0 and none.requires_grad
    with pytest.raises(ValueError, match="depth targets"):
        depth_loss(logits, torch.zeros(2, 2, 4, 4))
    with pytest.raises(ValueError, match="view_mask"):
        depth_loss(logits, depth, mask[:, :2])
    with pytest.raises(ValueError, match="logits"):
        depth_loss(logits[0], depth)


def test_depth_head_shapes():
    head = DepthHead(16, 12)
    assert head(torch.randn(2, 6, 16, 2, 6)).shape == (2, 6, 12, 2, 6)
    with pytest.raises(ValueError, match="pv"):
        head(torch.randn(6, 16, 2, 6))


@pytest.mark.parametrize("mode", ["mean", "sum", "stack"])
def test_weighted_lift_with_uniform_weights_is_the_masked_mean(rig, grid, mode):
    torch.manual_seed(0)
    plain = SparseLifter(rig, grid, HEIGHTS, mode)
    weighted = DepthWeightedLifter(rig, grid, 10, HEIGHTS, mode=mode)
    shape = (3, 6, 5, 2, 6) if mode == "mean" else (3, 6, len(HEIGHTS), 5, 2, 6)
    f = torch.randn(shape)
    mask = torch.ones(3, 6, dtype=torch.bool)
    mask[0, 1] = mask[2, 4] = False
    probs = torch.full((3, 6, 10, 2, 6), 0.1)
    a, ca = plain(f, mask)
    b, cb = weighted(f, probs, mask)
    torch.testing.assert_close(b, a, rtol=1e-5, atol=1e-6)
    assert torch.equal(ca, cb)
    # per-sample calibrations, one sample on a shifted rig: the lifts still agree group by group
    K = rig.intrinsics[None].repeat(3, 1, 1, 1)
    K[1, :, 0, 2] += 3.0
    T = rig.ego_T_cam[None].repeat(3, 1, 1, 1)
    cal = batch_calibration(rig, K, T, 3)
    torch.testing.assert_close(weighted(f, probs, mask, cal)[0], plain(f, mask, cal)[0], rtol=1e-5, atol=1e-6)


def test_weighted_lift_matches_a_per_pair_reference(rig, grid):
    torch.manual_seed(1)
    d = 6
    lifter = DepthWeightedLifter(rig, grid, d, HEIGHTS, mode="mean")
    f = torch.randn(2, 6, 4, 2, 6)
    probs = torch.randn(2, 6, d, 2, 6, requires_grad=True)
    mask = torch.ones(2, 6, dtype=torch.bool)
    mask[1, 3] = False
    bev, _ = lifter(f, probs.softmax(2), mask)
    # reference: every visible pair sampled with grid_sample; the p-weighted mean per cell
    p_all = probs.softmax(2)
    hw = grid.shape[0] * grid.shape[1]
    ref = torch.zeros(2, 4, hw)
    wsum = torch.zeros(2, hw)
    for j in range(lifter.num_pairs):
        c, t, xy, k = int(lifter.cam[j]), int(lifter.target[j]), lifter.coords[j], int(lifter.pair_bin[j])
        loc = xy.view(1, 1, 1, 2).expand(2, 1, 1, 2)
        fj = F.grid_sample(f[:, c], loc, align_corners=False, padding_mode="border")[:, :, 0, 0]  # (2, 4)
        pj = F.grid_sample(p_all[:, c, k : k + 1], loc, align_corners=False, padding_mode="border")[
            :, 0, 0, 0
        ]
        pj = pj * mask[:, c]
        ref[:, :, t % hw] += pj[:, None] * fj
        wsum[:, t % hw] += pj
    ref = (ref / wsum.clamp(min=1e-12)[:, None]).reshape(2, 4, *grid.shape)
    torch.testing.assert_close(bev.detach(), ref.detach(), rtol=1e-4, atol=1e-5)
    bev.sum().backward()
    assert probs.grad is not None and probs.grad.abs().sum() > 0
    with pytest.raises(ValueError, match="depth probabilities"):
        lifter(f, torch.rand(2, 6, d + 1, 2, 6), mask)


def test_model_depth_switches(tiny_model, rig):
    plain = tiny_model()
    assert plain.depth_head is None and plain.depth_lifter is None
    assert not any("depth" in k for k in plain.state_dict())
    tiny_model().load_state_dict(plain.state_dict())  # a checkpoint of today's model loads unchanged
    images = torch.rand(2, 6, 3, 32, 96)
    mask = torch.ones(2, 6, dtype=torch.bool)
    mask[1, 0] = False
    assert "pv_depth" not in plain.eval()(images, mask)
    head = tiny_model(depth_bins=8)
    out = head(images, mask)
    assert out["pv_depth"].shape == (2, 6, 8, 2, 6) and torch.equal(out["pv_depth_mask"], mask)
    lifted = tiny_model(depth_bins=8, depth_lift=True)
    assert set(lifted.state_dict()) == set(head.state_dict())  # the lift adds no parameters
    assert lifted(images, mask)["pred_points"].shape == out["pred_points"].shape
    with pytest.raises(ValueError, match="depth_lift"):
        tiny_model(depth_lift=True)
    with pytest.raises(ValueError, match="depth_bins"):
        tiny_model(depth_bins=-1)


def test_safemap_outputs_depth_in_training_and_evaluation(tiny_model):
    model = tiny_model("safemap", depth_bins=8, depth_lift=True)
    images = torch.rand(2, 6, 3, 32, 96)
    mask = torch.ones(2, 6, dtype=torch.bool)
    mask[0, 2] = False
    out = model.train()(images, mask)
    assert out["pv_depth"].shape == (2, 6, 8, 2, 6) and torch.equal(out["pv_depth_mask"], mask)
    assert "loss_rec" in out["aux_losses"]
    assert model.eval()(images, mask)["pv_depth"].shape == (2, 6, 8, 2, 6)


def _targets(grid, b, depth=None):
    import numpy as np

    pts = [[np.array([[-20.0, 3.0], [20.0, 3.0]], np.float32)] for _ in range(b)]
    labels = [torch.tensor([0]) for _ in range(b)]
    targets = build_targets(pts, labels, grid, 5)
    if depth is not None:
        for t, d in zip(targets, depth):
            t["depth"] = d
    return targets


def test_criterion_depth_term_and_the_one_line_without_targets(tiny_model, grid, caplog):
    model = tiny_model(depth_bins=8)
    out = model(torch.rand(2, 6, 3, 32, 96))
    crit = MapCriterion(grid=grid, weight_depth=3.0)
    depth = torch.full((2, 6, 4, 12), 12.0, dtype=torch.float16)  # stride-8 targets of 32 x 96 images
    losses = crit(out, _targets(grid, 2, depth))
    expected = 3.0 * depth_loss(out["pv_depth"], depth, out["pv_depth_mask"])
    torch.testing.assert_close(losses["loss_depth"], expected)
    assert 0.5 * math.log(8) * 3 < float(losses["loss_depth"].detach()) < 3 * math.log(8) * 3
    with caplog.at_level(logging.WARNING, logger="safemap_geo.models.losses"):
        for _ in range(3):
            off = crit(out, _targets(grid, 2))
    assert "loss_depth" not in off
    lines = [r for r in caplog.records if "depth" in r.getMessage()]
    assert len(lines) == 1 and "no depth targets" in lines[0].getMessage()
    assert "loss_depth" not in MapCriterion(grid=grid)(out, _targets(grid, 2, depth))  # weight 0: off
    with pytest.raises(ValueError, match="pv_depth"):
        crit(tiny_model()(torch.rand(2, 6, 3, 32, 96)), _targets(grid, 2, depth))
    with pytest.raises(ValueError, match="cannot be pooled"):
        crit(out, _targets(grid, 2, torch.ones(2, 6, 3, 12)))
    with pytest.raises(ValueError, match="weight_depth"):
        MapCriterion(weight_depth=-1.0)


def test_export_graph_takes_the_depth_head_and_refuses_the_depth_lift(tiny_model):
    from safemap_geo.deploy.graph import MapExportGraph

    images = torch.rand(1, 6, 3, 32, 96)
    mask = torch.ones(1, 6, dtype=torch.bool)
    model = tiny_model(depth_bins=8).eval()
    logits, points = MapExportGraph(model)(images, mask)
    torch.testing.assert_close(logits, model(images, mask)["pred_logits"], rtol=1e-4, atol=1e-5)
    with pytest.raises(ValueError, match="depth-weighted lift"):
        MapExportGraph(tiny_model(depth_bins=8, depth_lift=True))
