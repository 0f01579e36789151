"""Tests of safemap_geo.models.evidence (``gpvr.lift``) and of SafeMap's teacher passes."""

from __future__ import annotations

import pytest
import torch
from tiny_models import images, view_mask
from torch import nn

from safemap_geo.models.backbone import frozen_norm_statistics
from safemap_geo.models.baseline_state import load_baseline_state
from safemap_geo.models.evidence import EvidenceLift, combine_evidence

# ------------------------------------------------------------------------------ hand-built rasters
# one sample, one channel, four cells: observed only, reconstructed only, both, neither
OBS = torch.tensor([2.0, 0.0, 4.0, 0.0]).reshape(1, 1, 1, 4)
OBS_N = torch.tensor([1.0, 0.0, 2.0, 0.0]).reshape(1, 1, 4)
REC = torch.tensor([0.0, 3.0, 8.0, 0.0]).reshape(1, 1, 1, 4)
REC_N = torch.tensor([0.0, 2.0, 1.0, 0.0]).reshape(1, 1, 4)


def test_observed_only_where_observed():
    out = combine_evidence(OBS, OBS_N, REC, REC_N)
    assert out.flatten().tolist() == [2.0, 3.0, 4.0, 0.0]


def test_gate_weighs_observed_against_reconstructed_where_both_reach():
    gate = torch.full((1, 1, 1, 4), 0.75)
    out = combine_evidence(OBS, OBS_N, REC, REC_N, gate)
    # only the cell both reach is mixed: 0.75 * 4 + 0.25 * 8; the others take what reaches them
    assert out.flatten().tolist() == [2.0, 3.0, 5.0, 0.0]
    assert combine_evidence(OBS, OBS_N, REC, REC_N, torch.ones_like(gate)).flatten().tolist() == [
        2.0,
        3.0,
        4.0,
        0.0,
    ]


def test_the_three_states_reach_the_encoder_apart():
    lift = EvidenceLift("observed", channels=1)
    with torch.no_grad():
        lift.rec_coverage.fill_(10.0)
    out = lift(OBS, OBS_N, REC, REC_N, inv_heights=0.5)
    # observed: its lift; reconstructed: its lift + the reconstructed-coverage channel (count / Z = 1);
    # both: the observed lift + the channel for its one reconstructed sample (0.5); empty: nothing
    assert out.flatten().tolist() == [2.0, 3.0 + 10.0, 4.0 + 5.0, 0.0]


def test_gate_starts_at_one_half_and_learns():
    lift = EvidenceLift("gate", channels=1)
    out = lift(OBS, OBS_N, REC, REC_N, inv_heights=0.5)
    assert out.flatten().tolist() == [2.0, 3.0, 6.0, 0.0]  # rec_coverage starts at zero
    out[0, 0, 0, 2].backward()
    assert lift.gate.bias.grad.abs().item() > 0 and lift.rec_coverage.grad.abs().item() > 0


def test_bad_shapes_and_modes():
    with pytest.raises(ValueError, match="observed and reconstructed"):
        combine_evidence(OBS, OBS_N, REC[..., :3], REC_N)
    with pytest.raises(ValueError, match="reconstructed_count"):
        combine_evidence(OBS, OBS_N, REC, REC_N[..., :3])
    with pytest.raises(ValueError, match="gate must be"):
        combine_evidence(OBS, OBS_N, REC, REC_N, torch.ones(1, 2, 1, 4))
    with pytest.raises(ValueError, match="mode must be one of"):
        EvidenceLift("mean", 4)


# ------------------------------------------------------------------------------ SafeMap's lift
def _encoder_inputs(model, monkeypatch):
    seen = []
    original = model.bev_encoder.encode

    def spy(raster, coverage):
        seen.append((raster.detach().clone(), coverage.detach().clone()))
        return original(raster, coverage)

    monkeypatch.setattr(model.bev_encoder, "encode", spy)
    return seen


@pytest.mark.parametrize("lift", ["observed", "gate"])
def test_safemap_lift_keeps_observed_cells_and_counts_observed_only(tiny_model, lift, monkeypatch):
    model = tiny_model("safemap", gpvr={"lift": lift}).eval()
    seen = _encoder_inputs(model, monkeypatch)
    pv = torch.randn(1, 6, 16, 2, 6, generator=torch.Generator().manual_seed(3))
    mask = view_mask(1, {0: [0]})
    other = pv.clone()
    other[:, 0] = torch.randn_like(other[:, 0])  # another reconstruction of the missing camera
    with torch.no_grad():
        model.lift_reconstruction(pv, mask)
        model.lift_reconstruction(other, mask)
        observed, observed_count = model.bev_encoder.lift(pv, mask)
        _, all_count = model.bev_encoder.lift(pv, torch.ones_like(mask))
    (raster_a, cov_a), (raster_b, cov_b) = seen
    assert torch.equal(cov_a, observed_count) and torch.equal(cov_b, observed_count)
    only_rec = (observed_count == 0) & (all_count > 0)
    assert only_rec.any() and (observed_count > 0).any()
    # where only the reconstruction reaches, it is read; the empty cells stay empty
    changed = (raster_a - raster_b).abs().amax(1)
    assert bool((changed[only_rec] > 0).all())
    assert torch.equal(
        raster_a[:, :, (all_count == 0)[0]], torch.zeros_like(raster_a[:, :, (all_count == 0)[0]])
    )
    both = (observed_count > 0) & (all_count > observed_count)
    if lift == "observed":  # observed cells never read the reconstruction
        seen_cells = (observed_count > 0)[0]
        assert torch.equal(raster_a[:, :, seen_cells], observed[:, :, seen_cells])
        assert torch.equal(raster_a[:, :, seen_cells], raster_b[:, :, seen_cells])
    else:  # the gate (1/2 at the start) mixes both where both reach
        assert both.any() and bool((changed[both] > 0).all())


def test_safemap_mean_lift_is_the_all_views_lift_and_adds_nothing(tiny_model):
    model = tiny_model("safemap").eval()
    assert model.evidence is None and not any(k.startswith("evidence.") for k in model.state_dict())
    pv = torch.randn(2, 6, 16, 2, 6, generator=torch.Generator().manual_seed(4))
    mask = view_mask(2, {0: [1], 1: [2, 3]})
    with torch.no_grad():
        assert torch.equal(model.lift_reconstruction(pv, mask), model.pv_to_bev(pv, torch.ones_like(mask)))


def test_a_baseline_initialises_a_safemap_with_the_evidence_lift(tiny_model):
    base = tiny_model("baseline", seed=1)
    model = tiny_model("safemap", gpvr={"lift": "gate"})
    info = load_baseline_state(model, base.state_dict(), prefix="")
    assert {k for k in info["missing"] if k.startswith("evidence.")} == {
        "evidence.rec_coverage",
        "evidence.gate.weight",
        "evidence.gate.bias",
    }
    assert torch.equal(model.bev_encoder.project.weight, base.bev_encoder.project.weight)
    out = model.train()(images(), view_mask(2, {0: [0], 1: [5]}))
    assert torch.isfinite(out["pred_points"]).all()


def test_bad_lift_options(tiny_model):
    with pytest.raises(ValueError, match="gpvr.lift must be one of"):
        tiny_model("safemap", gpvr={"lift": "max"})
    with pytest.raises(ValueError, match="not available with depth_lift"):
        tiny_model("safemap", gpvr={"lift": "gate"}, depth_lift=True, depth_bins=4)


# ------------------------------------------------------------------------------ teacher passes
def _buffers(model: nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.clone() for k, v in model.named_buffers()}


def _same_buffers(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_a_teacher_pass_leaves_every_buffer_unchanged(tiny_model):
    model = tiny_model("safemap", norm="bn").train()
    before = _buffers(model)
    pv = model.teacher_pv(images(seed=2))
    bev = model.teacher_bev(pv)
    assert _same_buffers(before, _buffers(model))
    assert not pv.requires_grad and not bev.requires_grad
    assert all(m.training for m in model.modules())  # back in training mode
    # the teacher normalises with the running statistics: what evaluation mode computes
    with torch.no_grad():
        assert torch.equal(pv, model.eval().extract_pv(images(seed=2)))


@pytest.mark.parametrize("lift", ["mean", "gate"])
def test_training_buffers_follow_the_student_alone(tiny_model, lift):
    """A training step with the teacher (L_rec, D-BEVC) updates the normalisation buffers exactly as the
    student's pass alone does."""
    with_teacher = tiny_model("safemap", norm="bn", gpvr={"lift": lift}).train()
    student_only = tiny_model("safemap", norm="bn", gpvr={"lift": lift, "rec_weight": 0.0}).train()
    student_only.dbevc_enabled = False
    student_only.load_state_dict(with_teacher.state_dict())
    x, mask = images(seed=5), view_mask(2, {0: [0], 1: [2, 4]})
    torch.manual_seed(0)
    out = with_teacher(x, mask)
    assert float(out["aux_losses"]["loss_cor"]) > 0 and float(out["aux_losses"]["loss_rec"]) > 0
    torch.manual_seed(0)
    ref = student_only(x, mask)
    assert torch.equal(out["bev"], ref["bev"])
    assert _same_buffers(_buffers(with_teacher), _buffers(student_only))
    assert not _same_buffers(_buffers(with_teacher), _buffers(tiny_model("safemap", norm="bn")))


def test_frozen_norm_statistics_restores_modes():
    net = nn.Sequential(nn.Conv2d(1, 2, 1), nn.BatchNorm2d(2), nn.BatchNorm2d(2))
    net.train()
    net[2].eval()
    with pytest.raises(RuntimeError), frozen_norm_statistics(net):
        assert not net[1].training and not net[2].training and net[0].training
        raise RuntimeError("inside")
    assert net[1].training and not net[2].training and net[0].training
