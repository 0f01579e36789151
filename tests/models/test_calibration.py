"""Per-sample calibration through the models: fingerprints, LRU caches, lifting and G-PVR."""

from __future__ import annotations

import math

import pytest
import torch

from safemap_geo.geometry import BevGrid, CameraRig
from safemap_geo.models import MapTRLite, SparseLifter
from safemap_geo.models.calibration import (
    LRUCache,
    batch_calibration,
    calibration_fingerprints,
    rig_fingerprint,
)
from safemap_geo.models.gpvr import GPVR
from safemap_geo.models.safemap import SafeMap

GRID = BevGrid((-30.0, 30.0), (-15.0, 15.0), 3.0)


def _perturbed(rig: CameraRig, yaw_deg: float, focal: float, lift: float = 0.0) -> CameraRig:
    """The rig turned by ``yaw_deg`` about ego z, focal lengths scaled by ``focal``, raised by ``lift`` m."""
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    turn = torch.eye(4, dtype=torch.float64)
    turn[:2, :2] = torch.tensor([[c, -s], [s, c]], dtype=torch.float64)
    turn[2, 3] = lift
    K = rig.intrinsics.double().clone()
    K[:, 0, 0] *= focal
    K[:, 1, 1] *= focal
    return CameraRig(rig.names, K, turn @ rig.ego_T_cam.double(), rig.image_size)


def _batch(*rigs: CameraRig) -> tuple[torch.Tensor, torch.Tensor]:
    return (
        torch.stack([r.intrinsics.float() for r in rigs]),
        torch.stack([r.ego_T_cam.float() for r in rigs]),
    )


def test_lru_cache_is_bounded_and_keeps_recent():
    cache = LRUCache(2)
    built = []
    for k in ["a", "b", "a", "c"]:
        cache.get(k, lambda k=k: built.append(k) or k.upper())
    assert built == ["a", "b", "c"]  # the second "a" was a hit
    assert "a" in cache and "c" in cache and "b" not in cache and len(cache) == 2
    with pytest.raises(ValueError, match="maxsize"):
        LRUCache(0)


def test_fingerprints_equal_for_equal_calibrations(rig_float64):
    other = _perturbed(rig_float64, 5.0, 1.1)
    K, T = _batch(rig_float64, other, rig_float64)
    keys = calibration_fingerprints(K, T)
    assert keys[0] == keys[2] != keys[1]
    assert keys[0] == rig_fingerprint(rig_float64)


def test_batch_calibration_errors(rig_float64):
    K, T = _batch(rig_float64, rig_float64)
    assert batch_calibration(rig_float64, None, None, 2) is None
    with pytest.raises(ValueError, match="together"):
        batch_calibration(rig_float64, K, None, 2)
    with pytest.raises(ValueError, match=r"intrinsics must have shape \(B, N, 3, 3\) = \(2, 6, 3, 3\)"):
        batch_calibration(rig_float64, K[:, :5], T, 2)
    bad = T.clone()
    bad[1, 0, 0, 0] = float("nan")
    with pytest.raises(ValueError, match="ego_T_cam must be finite"):
        batch_calibration(rig_float64, K, bad, 2)
    bad = T.clone()
    bad[1, 2, :3, :3] *= 2.0
    with pytest.raises(ValueError, match="CAM_FRONT_LEFT.*not orthonormal"):
        batch_calibration(rig_float64, K, bad, 2)
    cal = batch_calibration(rig_float64, K, T, 2)
    assert cal.uniform() == rig_fingerprint(rig_float64) and cal.groups() == [(cal.keys[0], [0, 1])]


def test_sparse_lifter_uses_each_samples_calibration(rig_float64):
    other = _perturbed(rig_float64, 7.0, 0.8, lift=0.3)
    lift_a = SparseLifter(rig_float64, GRID, (0.0, 0.5), "mean")
    lift_b = SparseLifter(other, GRID, (0.0, 0.5), "mean")
    torch.manual_seed(0)
    feats = torch.randn(3, 6, 5, 4, 12)
    mask = torch.ones(3, 6, dtype=torch.bool)
    mask[1, 2] = False
    K, T = _batch(other, rig_float64, other)
    cal = batch_calibration(rig_float64, K, T, 3)
    bev, cov = lift_a(feats, mask, cal)
    ref_b, cov_b = lift_b(feats, mask)
    ref_a, cov_a = lift_a(feats, mask)
    for i, (ref, c) in enumerate([(ref_b, cov_b), (ref_a, cov_a), (ref_b, cov_b)]):
        torch.testing.assert_close(bev[i], ref[i], rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(cov[i], c[i])
    assert not torch.allclose(ref_a[0], ref_b[0])  # the calibrations do lift differently
    # a uniform batch in the construction rig's calibration takes the buffers' path: same result, no new entry
    K, T = _batch(rig_float64, rig_float64, rig_float64)
    before = len(lift_a._calibrated_pairs)
    torch.testing.assert_close(lift_a(feats, mask, batch_calibration(rig_float64, K, T, 3))[0], ref_a)
    assert len(lift_a._calibrated_pairs) == before


def test_lifter_calibration_cache_is_bounded(rig_float64):
    lifter = SparseLifter(rig_float64, GRID, (0.0,), "mean", calibration_cache=3)
    feats = torch.randn(1, 6, 2, 4, 12)
    for k in range(6):
        K, T = _batch(_perturbed(rig_float64, float(k + 1), 1.0))
        lifter(feats, None, batch_calibration(rig_float64, K, T, 1))
    assert len(lifter._calibrated_pairs) == 3 and len(lifter._calibrated_matrices) == 3


def _tiny(cls, rig, **kw):
    torch.manual_seed(0)
    return cls(
        rig,
        GRID,
        num_vec=4,
        num_pts=4,
        pv_channels=8,
        bev_channels=16,
        heights=(0.0, 0.5),
        backbone_widths=(8, 8, 16),
        bev_mid_channels=8,
        d_model=16,
        num_layers=1,
        num_heads=2,
        num_points=2,
        ffn_dim=16,
        **kw,
    ).eval()


def test_maptr_per_sample_calibration_equals_a_model_built_for_it(rig_float64):
    other = _perturbed(rig_float64, -6.0, 1.2)
    model_a = _tiny(MapTRLite, rig_float64)
    model_b = _tiny(MapTRLite, other)
    model_b.load_state_dict(model_a.state_dict())
    images = torch.rand(3, 6, 3, 32, 96)
    K, T = _batch(rig_float64, other, other)
    with torch.no_grad():
        mixed = model_a(images, intrinsics=K, ego_T_cam=T)["pred_points"]
        plain_a = model_a(images)["pred_points"]
        plain_b = model_b(images)["pred_points"]
        same = model_a(images, intrinsics=K[:1].expand(3, -1, -1, -1), ego_T_cam=T[:1].expand(3, -1, -1, -1))
    torch.testing.assert_close(mixed[0], plain_a[0], rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(mixed[1:], plain_b[1:], rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(same["pred_points"], plain_a)
    with pytest.raises(ValueError, match="ego_T_cam"):
        model_a(images, intrinsics=K, ego_T_cam=T[:2])


@pytest.mark.parametrize("sampler", ["ray", "image"])
def test_gpvr_uses_each_samples_calibration(rig_float64, sampler):
    rig32 = rig_float64.to(dtype=torch.float32)
    other = _perturbed(rig_float64, 9.0, 0.9).to(dtype=torch.float32)
    torch.manual_seed(0)
    g_a = GPVR(rig32, 16, (2, 6), sampler=sampler, num_points=4, num_heads=2).eval()
    g_b = GPVR(other, 16, (2, 6), sampler=sampler, num_points=4, num_heads=2).eval()
    g_b.load_state_dict(g_a.state_dict())
    pv = torch.randn(2, 6, 16, 2, 6)
    mask = torch.ones(2, 6, dtype=torch.bool)
    mask[:, 0] = False
    K, T = _batch(other, rig32)
    cal = batch_calibration(rig32, K, T, 2)
    for grad in (False, True):
        with torch.set_grad_enabled(grad):
            rec = g_a(pv, mask, cal).features
            ref_b, ref_a = g_b(pv, mask).features, g_a(pv, mask).features
        torch.testing.assert_close(rec[0], ref_b[0], rtol=1e-4, atol=1e-5)
        torch.testing.assert_close(rec[1], ref_a[1], rtol=1e-4, atol=1e-5)
    assert not torch.allclose(ref_a[0], ref_b[0], atol=1e-4)


def test_safemap_training_forward_with_calibration(rig_float64):
    other = _perturbed(rig_float64, 4.0, 1.1)
    model = _tiny(
        SafeMap, rig_float64, gpvr={"sampler": "ray", "num_points": 2, "num_heads": 2}, shared_pv=True
    ).train()
    images = torch.rand(2, 6, 3, 32, 96)
    mask = torch.ones(2, 6, dtype=torch.bool)
    mask[0, 1] = False
    K, T = _batch(other, rig_float64)
    out = model(images, mask, intrinsics=K, ego_T_cam=T)
    loss = out["pred_points"].sum() + sum(out["aux_losses"].values())
    loss.backward()
    assert torch.isfinite(loss) and out["aux_losses"]["loss_cor"] > 0
