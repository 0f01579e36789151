"""Tests of safemap_geo.models.maptr: the output contract, input validation, missing views, overfitting."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from safemap_geo.eval.chamfer_ap import decode_predictions, evaluate
from safemap_geo.geometry import BevGrid
from safemap_geo.models import MapCriterion, MapTRLite, build_targets
from safemap_geo.models.maptr import validate_inputs

SIZE = (32, 88)  # the rig_32x88 fixture's
GRID = BevGrid(resolution=2.0)
TINY = dict(
    num_vec=8,
    num_pts=20,
    pv_channels=16,
    bev_channels=32,
    backbone_widths=(8, 16, 32),
    backbone_blocks=(0, 1, 1),
    pv_stride=8,
    bev_mid_channels=16,
    d_model=32,
    num_layers=2,
    num_heads=4,
    num_points=4,
    ffn_dim=64,
)


@pytest.fixture()
def one_thread():
    """Tiny models run faster on one thread (and do not fight other processes for the cores)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def _model(rig, **kw) -> MapTRLite:
    torch.manual_seed(0)
    return MapTRLite(rig, GRID, **{**TINY, **kw})


def test_output_contract_and_backward(rig_32x88, one_thread):
    model = _model(rig_32x88, num_layers=3, bev_seg=True)
    images = torch.rand(2, 6, 3, *SIZE)
    out = model(images)
    assert out["pred_logits"].shape == (2, 8, 3)
    assert out["pred_points"].shape == (2, 8, 20, 2)
    assert ((out["pred_points"] >= 0) & (out["pred_points"] <= 1)).all()
    assert len(out["aux_outputs"]) == 2
    assert all(a["pred_points"].shape == (2, 8, 20, 2) for a in out["aux_outputs"])
    assert out["bev"].shape == (2, 32, *GRID.shape)
    assert out["bev_seg"].shape == (2, 3, *GRID.shape)
    assert out["aux_losses"] == {}
    gt = [[np.array([[-20.0, 3.0], [20.0, 4.0]])], [np.array([[-20.0, -3.0], [20.0, -4.0]])]]
    targets = build_targets(gt, [torch.tensor([0]), torch.tensor([2])], GRID, 20)
    losses = MapCriterion(weight_seg=1.0, grid=GRID)(out, targets)
    losses["loss"].backward()
    for name in (
        "backbone.stem.0.0.weight",
        "bev_encoder.project.weight",
        "decoder.layers.0.cross_attn.sampling_offsets.weight",
        "decoder.cls_heads.2.6.bias",
        "seg_head.weight",
    ):
        grad = dict(model.named_parameters())[name].grad
        assert grad is not None and grad.abs().sum() > 0, name
    assert "bev_seg" not in _model(rig_32x88)(images)


def test_stages_compose_to_forward(rig_32x88, one_thread):
    model = _model(rig_32x88).eval()
    images = torch.rand(1, 6, 3, *SIZE)
    mask = torch.tensor([[True, True, False, True, True, True]])
    with torch.no_grad():
        pv = model.extract_pv(images, mask)
        assert pv.shape == (1, 6, 16, SIZE[0] // 8, SIZE[1] // 8)
        staged = model.decode(model.pv_to_bev(pv, mask))
        full = model(images, mask)
    assert torch.equal(staged["pred_points"], full["pred_points"])


@pytest.mark.parametrize("train", [True, False])
def test_a_missing_view_never_leaks(rig_32x88, one_thread, train):
    model = _model(rig_32x88).train(train)
    images = torch.rand(2, 6, 3, *SIZE)
    mask = torch.ones(2, 6, dtype=torch.bool)
    mask[0, 3] = False
    other = images.clone()
    other[0, 3] = torch.rand(3, *SIZE)  # a different picture behind the masked view
    with torch.no_grad():
        a, b = model(images, mask), model(other, mask)
        c = model(other)
    assert torch.equal(a["pred_points"], b["pred_points"]) and torch.equal(a["bev"], b["bev"])
    assert not torch.equal(a["bev"][0], c["bev"][0])  # the view is used when available


@pytest.mark.parametrize(
    "shape, match",
    [
        ((1, 5, 3, *SIZE), r"\(B, 6, 3, 32, 88\).*got \(1, 5, 3, 32, 88\)"),
        ((1, 6, 3, 32, 80), r"\(B, 6, 3, 32, 88\).*got \(1, 6, 3, 32, 80\)"),
        ((6, 3, *SIZE), r"got \(6, 3, 32, 88\)"),
    ],
)
def test_image_shape_errors_name_expected_and_actual(rig_32x88, shape, match):
    with pytest.raises(ValueError, match=match):
        _model(rig_32x88)(torch.zeros(shape))


def test_non_finite_images_and_bad_view_masks_are_rejected(rig_32x88):
    model = _model(rig_32x88)
    images = torch.rand(2, 6, 3, *SIZE)
    bad = images.clone()
    bad[1, 2, 0, 5, 5] = float("nan")
    with pytest.raises(ValueError, match="images contain NaN or inf"):
        model(bad)
    bad[1, 2, 0, 5, 5] = float("-inf")
    with pytest.raises(ValueError, match="images contain NaN or inf"):
        model(bad)
    # finite values whose sum overflows float32 are accepted (the quick sum check falls back to the exact one)
    assert validate_inputs(torch.full((1, 6, 3, *SIZE), 3e38), rig_32x88).all()
    mask = torch.ones(2, 6, dtype=torch.bool)
    mask[1] = False
    with pytest.raises(ValueError, match="all views missing in sample 1"):
        model(images, mask)
    with pytest.raises(ValueError, match="bool tensor"):
        model(images, torch.ones(2, 6))
    with pytest.raises(ValueError, match=r"\(B, N\) = \(2, 6\)"):
        model(images, torch.ones(2, 5, dtype=torch.bool))
    with pytest.raises(ValueError, match="floating point"):
        model(torch.zeros(2, 6, 3, *SIZE, dtype=torch.uint8))


def _overfit_data(rng: np.random.Generator, n: int = 4):
    """Per sample two wavy lines (divider, boundary) and a closed crossing ring, metres."""
    gt_pts, gt_labels = [], []
    xs = np.linspace(-25, 25, 5)
    for _ in range(n):
        y1, y2 = rng.uniform(-12, -2), rng.uniform(2, 12)
        x0, y0 = rng.uniform(-20, 15), rng.uniform(-10, 5)
        ring = np.array([[x0, y0], [x0 + 4, y0], [x0 + 4, y0 + 5], [x0, y0 + 5], [x0, y0]])
        gt_pts.append(
            [np.stack([xs, y1 + rng.normal(0, 1, 5)], 1), np.stack([xs, y2 + rng.normal(0, 1, 5)], 1), ring]
        )
        gt_labels.append(torch.tensor([0, 2, 1]))
    return gt_pts, gt_labels


@pytest.mark.slow
def test_overfits_four_samples(rig_32x88, one_thread):
    """4 random-image samples with 3 GT vectors each: Chamfer mAP >= 0.9 on them within 300 steps."""
    model = _model(rig_32x88)
    criterion = MapCriterion(grid=GRID)
    gt_pts, gt_labels = _overfit_data(np.random.default_rng(0))
    images = torch.rand(4, 6, 3, *SIZE, generator=torch.Generator().manual_seed(1))
    targets = build_targets(gt_pts, gt_labels, GRID, 20)
    ground_truth = [{"pts": p, "labels": lab.numpy()} for p, lab in zip(gt_pts, gt_labels)]
    optim = torch.optim.AdamW(model.parameters(), lr=2e-3, weight_decay=0.0)
    history = []
    for step in range(1, 301):
        losses = criterion(model(images), targets)
        optim.zero_grad()
        losses["loss"].backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 35.0)
        optim.step()
        if step % 25 == 0:
            model.eval()
            with torch.no_grad():
                out = model(images)
            model.train()
            preds = decode_predictions(
                out["pred_logits"], GRID.normalized_to_metric(out["pred_points"]), k=20
            )
            history.append(evaluate(preds, ground_truth)["mAP"])
            if history[-1] >= 0.9:
                break
    assert history[-1] >= 0.9, f"mAP every 25 steps: {history}"
    assert history[0] < 0.9  # it had to learn
