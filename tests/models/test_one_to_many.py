"""Tests of safemap_geo.models.one_to_many and its use in the decoder, the model and the criterion."""

from __future__ import annotations

import pytest
import torch

from safemap_geo.geometry import BevGrid
from safemap_geo.models.decoder import MapDecoder
from safemap_geo.models.losses import MapCriterion
from safemap_geo.models.one_to_many import OneToMany, group_mask, repeat_targets
from safemap_geo.models.targets import build_targets

GRID = BevGrid(resolution=3.0)
DEC = dict(
    num_vec=4, num_pts=5, d_model=16, num_layers=2, num_heads=2, num_points=2, ffn_dim=32, bev_channels=8
)


def test_parse_defaults_and_errors():
    assert OneToMany.parse(None) == OneToMany(0, 6, 1.0) and not OneToMany.parse(None).enabled
    assert OneToMany.parse({"queries": 20, "k": 2}) == OneToMany(20, 2, 1.0)
    for bad, word in (
        ({"queries": -1}, "queries"),
        ({"k": 0}, "k"),
        ({"k": 1.5}, "k"),
        ({"weight": -0.1}, "weight"),
        ({"queries": True}, "queries"),
        ({"repeats": 2}, "unknown keys"),
    ):
        with pytest.raises(ValueError, match=word):
            OneToMany.parse(bad)
    with pytest.raises(ValueError, match="mapping"):
        OneToMany.parse(3)


def test_group_mask_blocks_across_groups_only():
    m = group_mask(2, 3)
    assert m.shape == (5, 5) and m.dtype == torch.bool
    assert not m[:2, :2].any() and not m[2:, 2:].any()
    assert m[:2, 2:].all() and m[2:, :2].all()


def test_repeat_targets_instance_major():
    t = build_targets([[torch.tensor([[0.0, 0.0], [5.0, 1.0]]).numpy()]], [torch.tensor([2])], GRID, 5)
    t2 = build_targets(
        [[torch.tensor([[0.0, 0.0], [5.0, 1.0]]).numpy(), torch.tensor([[-3.0, 2.0], [1.0, 4.0]]).numpy()]],
        [torch.tensor([2, 0])],
        GRID,
        5,
    )
    r = repeat_targets(t2, 3)[0]
    assert r["labels"].tolist() == [2, 2, 2, 0, 0, 0]
    assert torch.equal(r["perms"][:3], t[0]["perms"].expand(3, -1, -1, -1))
    assert r["perm_valid"].shape[0] == 6 and "seg" not in r


def test_extra_queries_leave_the_one_to_one_group_unchanged():
    """Attention between the groups is masked: with the same weights, the one-to-one outputs in training are
    those of a decoder without the extra queries, and evaluation returns no extra group."""
    torch.manual_seed(0)
    plain = MapDecoder(GRID, **DEC)
    torch.manual_seed(1)
    hybrid = MapDecoder(GRID, **DEC, num_extra=6)
    missing, unexpected = hybrid.load_state_dict(plain.state_dict(), strict=False)
    assert missing == ["extra_embedding.weight"] and not unexpected
    bev = torch.randn(2, 8, *GRID.shape)
    for a, b in zip(plain.train()(bev), hybrid.train()(bev)):
        torch.testing.assert_close(b["pred_logits"], a["pred_logits"], rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(b["pred_points"], a["pred_points"], rtol=1e-5, atol=1e-6)
        assert b["one2many"]["pred_logits"].shape == (2, 6, 3)
        assert b["one2many"]["pred_points"].shape == (2, 6, 5, 2)
    for b in hybrid.eval()(bev):
        assert set(b) == {"pred_logits", "pred_points"} and b["pred_logits"].shape == (2, 4, 3)


def test_without_the_mask_the_groups_would_interact():
    """The equality above depends on the mask: dropping it changes the one-to-one outputs."""
    torch.manual_seed(1)
    hybrid = MapDecoder(GRID, **DEC, num_extra=6).train()
    bev = torch.randn(2, 8, *GRID.shape)
    masked = hybrid(bev)[-1]["pred_logits"]
    x, pos, ref = hybrid.queries(extra=True)
    layer = hybrid.layers[0]
    ref_grid = GRID.normalized_to_grid_sample(ref).reshape(1, -1, 2)
    value = hybrid.value_proj(bev)
    with_mask = layer(x, pos, ref_grid, value, group_mask(4, 6))[:, :4]
    without = layer(x, pos, ref_grid, value, None)[:, :4]
    assert not torch.allclose(with_mask, without, atol=1e-4)
    assert masked.shape == (2, 4, 3)


def test_model_and_criterion_train_with_the_extra_group(tiny_model, rig):
    model = tiny_model(one_to_many={"queries": 8, "k": 2, "weight": 0.5}).train()
    images = torch.rand(2, len(rig), 3, *rig.image_size)
    out = model(images)
    assert out["one2many"]["k"] == 2 and out["one2many"]["weight"] == 0.5
    assert len(out["one2many"]["layers"]) == 2
    assert all("one2many" not in layer for layer in out["aux_outputs"])
    targets = build_targets(
        [[torch.tensor([[-20.0, 1.0], [20.0, 2.0]]).numpy()], []],
        [torch.tensor([0]), torch.tensor([])],
        GRID,
        5,
    )
    crit = MapCriterion(grid=GRID)
    losses = crit(out, targets)
    assert {"o2m.loss_cls", "o2m.loss_pts", "o2m.d0.loss_dir"} <= set(losses)
    plain = crit({k: v for k, v in out.items() if k != "one2many"}, targets)
    extra = sum(v for k, v in losses.items() if k.startswith("o2m."))
    torch.testing.assert_close(losses["loss"], plain["loss"] + extra)
    # the weight scales the group's terms; weight 0 drops them
    out["one2many"]["weight"] = 1.0
    doubled = crit(out, targets)
    torch.testing.assert_close(doubled["o2m.loss_pts"], 2 * losses["o2m.loss_pts"])
    out["one2many"]["weight"] = 0.0
    assert not any(k.startswith("o2m.") for k in crit(out, targets))
    losses["loss"].backward()
    assert model.decoder.extra_embedding.weight.grad.abs().sum() > 0
    assert "one2many" not in model.eval()(images)


def test_repeated_gt_count_normalises():
    """Each repeated GT is matched to its own extra query: with k copies the point loss per instance is the
    one-to-one loss per instance when every extra query predicts that GT exactly."""
    t = build_targets([[torch.tensor([[-20.0, 1.0], [20.0, 2.0]]).numpy()]], [torch.tensor([1])], GRID, 5)
    crit = MapCriterion(grid=GRID)
    pts = t[0]["points"][None].expand(1, 3, -1, -1).clone()
    logits = torch.full((1, 3, 3), -5.0)
    logits[:, :, 1] = 5.0
    layer = {"pred_logits": logits, "pred_points": pts}
    losses = crit.one_to_many_losses({"layers": [layer], "k": 3, "weight": 1.0}, t, 1.0)
    assert float(losses["o2m.loss_pts"]) == pytest.approx(0.0, abs=1e-6)
    assert float(losses["o2m.loss_cls"]) < 1e-3


def test_baseline_weights_cross_the_one_to_many_switch(tiny_model):
    """A baseline trained with extra queries initialises a model without them (and the reverse): the extra
    queries are training-only."""
    from safemap_geo.models.baseline_state import load_baseline_state

    hybrid = tiny_model(one_to_many={"queries": 8})
    plain = tiny_model(seed=1)
    info = load_baseline_state(plain, hybrid.state_dict(), prefix="")
    assert "decoder.extra_embedding.weight" not in info["loaded"]
    torch.testing.assert_close(
        plain.decoder.instance_embedding.weight, hybrid.decoder.instance_embedding.weight
    )
    info = load_baseline_state(tiny_model(seed=2, one_to_many={"queries": 8}), plain.state_dict(), prefix="")
    assert info["missing"] == ["decoder.extra_embedding.weight"]
