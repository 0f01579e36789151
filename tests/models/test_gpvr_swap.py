"""Tests of safemap_geo.models.gpvr_swap and SafeMap's feature swap."""

from __future__ import annotations

import pytest
import torch

from safemap_geo.geometry import ground_covisibility
from safemap_geo.models.abilities import abilities_of
from safemap_geo.models.gpvr_swap import SWAP_MODES, covered_by_available, swap_reconstruction


def _images(b=2, seed=0):
    return torch.rand(b, 6, 3, 32, 96, generator=torch.Generator().manual_seed(seed))


def _mask(b=2):
    m = torch.ones(b, 6, dtype=torch.bool)
    m[0, 0] = False  # CAM_FRONT
    m[1, [1, 3]] = False  # CAM_FRONT_RIGHT, CAM_BACK
    return m


def _pvs(b=2, n=6, c=3, h=4, w=5):
    g = torch.Generator().manual_seed(3)
    return torch.randn(b, n, c, h, w, generator=g), torch.randn(b, n, c, h, w, generator=g)


# ------------------------------------------------------------------------------------ the pure function
def test_none_returns_the_reconstruction_itself():
    rec, true = _pvs()
    assert swap_reconstruction(rec, true, _mask(), "none") is rec


def test_mean_puts_the_mean_into_the_missing_slots_only():
    rec, _ = _pvs()
    mean = torch.randn(6, 3, 4, 5, dtype=torch.float64)
    out = swap_reconstruction(rec, None, _mask(), "mean", mean=mean)
    mask = _mask()
    assert torch.equal(out[mask], rec[mask])
    for b, cam in (~mask).nonzero().tolist():
        assert torch.equal(out[b, cam], mean[cam].float())


def test_oracle_puts_the_truth_into_the_missing_slots_only():
    rec, true = _pvs()
    mask = _mask()
    out = swap_reconstruction(rec, true, mask, "oracle")
    assert torch.equal(out[mask], rec[mask]) and torch.equal(out[~mask], true[~mask])


def test_oracle_covered_takes_the_truth_exactly_where_covered():
    rec, true = _pvs()
    mask = _mask()
    covered = torch.rand(2, 6, 4, 5, generator=torch.Generator().manual_seed(5)) > 0.5
    out = swap_reconstruction(rec, true, mask, "oracle_covered", covered=covered)
    missing = ~mask[:, :, None, None].expand_as(covered)
    where = (missing & covered)[:, :, None].expand_as(rec)
    assert torch.equal(out[where], true[where])
    assert torch.equal(out[~where], rec[~where])  # G-PVR's output elsewhere, the available views kept
    assert where.any() and (~where & missing[:, :, None].expand_as(rec)).any()


def test_covered_by_available_reduces_over_the_available_cameras():
    cov = torch.zeros(3, 3, 1, 2, dtype=torch.bool)
    cov[0, 1, 0, 0] = True  # camera 1 sees camera 0's pixel (0, 0)
    cov[0, 2, 0, 1] = True  # camera 2 sees camera 0's pixel (0, 1)
    mask = torch.tensor([[False, True, False], [False, False, True]])
    out = covered_by_available(cov, mask)
    assert out[0, 0].tolist() == [[True, False]] and out[1, 0].tolist() == [[False, True]]
    assert not out[:, 1:].any()


def test_bad_swap_arguments_are_named():
    rec, true = _pvs()
    with pytest.raises(ValueError, match="unknown G-PVR swap mode 'perfect'"):
        swap_reconstruction(rec, true, _mask(), "perfect")
    with pytest.raises(ValueError, match="needs mean of shape"):
        swap_reconstruction(rec, true, _mask(), "mean", mean=torch.zeros(6, 3, 4, 4))
    with pytest.raises(ValueError, match="needs true_pv"):
        swap_reconstruction(rec, None, _mask(), "oracle")
    with pytest.raises(ValueError, match="needs covered"):
        swap_reconstruction(rec, true, _mask(), "oracle_covered")
    with pytest.raises(ValueError, match="view_mask"):
        swap_reconstruction(rec, true, _mask()[:, :5], "oracle")


# ---------------------------------------------------------------------------------------------- SafeMap
@pytest.fixture(scope="module")
def safemap(tiny_model):
    return tiny_model("safemap").eval()


def _student(model, pv, mask):
    with torch.no_grad():
        return model._student(pv, mask)


def test_none_leaves_safemap_bitwise_unchanged(safemap):
    images, mask = _images(), _mask()
    with torch.no_grad():
        before = safemap(images, mask)
        safemap.set_feature_swap("none")
        after = safemap(images, mask)
    assert safemap.feature_swap is None and not abilities_of(safemap).reads_missing_views
    for key in ("pred_logits", "pred_points", "bev"):
        assert torch.equal(before[key], after[key]), key


def test_oracle_lifts_the_complete_view_bev(safemap):
    images, mask = _images(), _mask()
    with torch.no_grad():
        true = safemap.extract_pv(images)
        complete_bev = safemap.pv_to_bev(true, torch.ones_like(mask))
        gpvr_bev, _ = _student(safemap, true, mask)
    try:
        safemap.set_feature_swap("oracle")
        assert abilities_of(safemap).reads_missing_views
        bev, rec = _student(safemap, true, mask)
        assert torch.equal(rec.pv, true)  # G-PVR's output replaced by the truth in every missing slot
        assert torch.allclose(bev, complete_bev, atol=1e-6)
        assert not torch.allclose(gpvr_bev, complete_bev, atol=1e-3)  # G-PVR's own lift differs
        # forward extracts the complete images itself: the same map as the complete-view BEV decoded
        with torch.no_grad():
            out = safemap(images, mask)
            want = safemap.decode(complete_bev)
        assert torch.allclose(out["pred_logits"], want["pred_logits"], atol=1e-5)
    finally:
        safemap.set_feature_swap("none")


@pytest.mark.parametrize("lift", ["gate", "observed"])
def test_the_oracle_is_lifted_as_the_model_lifts_its_reconstruction(tiny_model, lift):
    model = tiny_model("safemap", gpvr={"lift": lift}).eval()
    images, mask = _images(), _mask()
    with torch.no_grad():
        true = model.extract_pv(images)
        want = model.lift_reconstruction(true, mask)  # the truth in the rebuilt slots, lifted as rebuilt
        model.set_feature_swap("oracle")
        bev, rec = _student(model, true, mask)
    assert torch.equal(rec.pv, true) and torch.allclose(bev, want, atol=1e-6)


def test_oracle_covered_and_mean_in_the_lift(safemap):
    images, mask = _images(), _mask()
    with torch.no_grad():
        true = safemap.extract_pv(images)
        _, plain = _student(safemap, true, mask)
    try:
        safemap.set_feature_swap("oracle_covered")
        _, rec = _student(safemap, true, mask)
        cov = ground_covisibility(safemap.rig, safemap.pv_size, safemap.pv_stride)
        covered = covered_by_available(cov, mask)
        missing = (~mask)[:, :, None, None] & covered
        where = missing[:, :, None].expand_as(true)
        assert where.any()
        assert torch.equal(rec.pv[where], true[where]) and torch.equal(rec.pv[~where], plain.pv[~where])
        mean = torch.randn(6, *true.shape[2:])
        safemap.set_feature_swap("mean", mean)
        assert not abilities_of(safemap).reads_missing_views
        _, rec = _student(safemap, true, mask)
        for b, cam in (~mask).nonzero().tolist():
            assert torch.equal(rec.pv[b, cam], mean[cam])
        assert torch.equal(rec.pv[mask], plain.pv[mask])
    finally:
        safemap.set_feature_swap("none")


def test_set_feature_swap_refuses_what_it_cannot_do(tiny_model):
    model = tiny_model("safemap")
    with pytest.raises(ValueError, match="unknown G-PVR swap mode"):
        model.set_feature_swap("best")
    with pytest.raises(ValueError, match="needs a mean of shape"):
        model.set_feature_swap("mean")
    model.disable_reconstruction()
    for mode in SWAP_MODES[1:]:
        with pytest.raises(ValueError, match="has no G-PVR"):
            model.set_feature_swap(mode, torch.zeros(6, 16, *model.pv_size))
    temporal = tiny_model("safemap", temporal_fusion=True)
    with pytest.raises(ValueError, match="single-frame models"):
        temporal.set_feature_swap("oracle")
    temporal.set_feature_swap("mean", torch.zeros(6, 16, *model.pv_size))  # the mean needs no truth
    assert temporal.feature_swap.mode == "mean"


def test_coverage_follows_each_samples_calibration(safemap):
    from safemap_geo.geometry import CameraRig
    from safemap_geo.models.calibration import batch_calibration
    from safemap_geo.models.gpvr_swap import FeatureSwap

    rig = safemap.rig
    other = CameraRig.from_yaws(rig.names, [0, -70, 70, 180, 110, -110], rig.image_size, hfov_deg=80.0)
    K = torch.stack([rig.intrinsics, other.intrinsics.float()])
    T = torch.stack([rig.ego_T_cam, other.ego_T_cam.float()])
    calibration = batch_calibration(rig, K, T, 2)
    swap = FeatureSwap("oracle_covered", rig, safemap.pv_size, safemap.pv_stride)
    mask = _mask()
    got = swap.covered(mask, calibration)
    own = covered_by_available(ground_covisibility(rig, safemap.pv_size, safemap.pv_stride), mask[:1])
    wider = ground_covisibility(calibration.rigs[calibration.keys[1]], safemap.pv_size, safemap.pv_stride)
    assert torch.equal(got[:1], own) and torch.equal(got[1:], covered_by_available(wider, mask[1:]))
    assert not torch.equal(got[1:], covered_by_available(swap.covisibility, mask[1:]))  # not the model's rig
