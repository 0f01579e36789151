import pytest
import torch

from safemap_geo.geometry import BevGrid, CameraRig
from safemap_geo.lit.reconstruction import feature_mean, reconstruction_quality
from safemap_geo.models.gpvr import Reconstruction
from safemap_geo.models.maptr import MapTRLite
from safemap_geo.models.safemap import SafeMap

SIZE = (32, 96)
TINY = dict(
    pv_channels=16,
    bev_channels=16,
    bev_mid_channels=16,
    d_model=16,
    ffn_dim=32,
    num_layers=1,
    num_vec=5,
    num_pts=4,
    backbone_widths=(8, 16, 16),
    heights=(0.0,),
)


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    rig = CameraRig.nuscenes(SIZE)
    return SafeMap(rig, BevGrid(resolution=3.0), gpvr={"num_heads": 2, "num_points": 2}, **TINY).eval()


def _loader(batches=2):
    gen = torch.Generator().manual_seed(1)
    return [{"images": torch.rand(2, 6, 3, *SIZE, generator=gen)} for _ in range(batches)]


def test_scores_against_the_complete_view_features(model, monkeypatch):
    names = model.rig.names
    loader = _loader()
    q = reconstruction_quality(model, loader, names)
    assert set(q) == {*names, "all"}
    for cam in names:
        assert q[cam]["r2_gpvr"] <= 1.0 and q[cam]["cells"] > 0
    # the reference (mean of the other views) computed directly for one camera
    with torch.inference_mode():
        pv = torch.cat([model.extract_pv(b["images"]) for b in loader]).double()
    target = pv[:, 0]
    mean_views = (pv.sum(1) - target) / 5
    sst = (target - target.mean(dim=(0, 2, 3), keepdim=True)).square().sum()
    expected = 1 - (mean_views - target).square().sum() / sst
    assert q[names[0]]["r2_mean_of_views"] == pytest.approx(float(expected), abs=1e-9)

    def oracle(
        pv, mask, calibration=None
    ):  # returns the missing view's own features: a perfect reconstruction
        b, cam = (~mask).nonzero(as_tuple=True)
        return Reconstruction(pv, pv[b, cam], b, cam)

    monkeypatch.setattr(model, "reconstruct", oracle)
    perfect = reconstruction_quality(model, loader, names, max_batches=1)
    assert all(v["r2_gpvr"] == pytest.approx(1.0) for v in perfect.values())


def test_needs_gpvr_and_data(model):
    base = MapTRLite(model.rig, model.grid, **TINY).eval()
    with pytest.raises(ValueError, match="needs a SafeMap checkpoint"):
        reconstruction_quality(base, _loader(), model.rig.names)
    with pytest.raises(ValueError, match="no batch"):
        reconstruction_quality(model, [], model.rig.names)


def test_zero_point_is_the_training_mean_per_position(model):
    names = model.rig.names
    train, val = _loader(2), _loader(1)
    ref = feature_mean(model, train)
    with torch.inference_mode():
        pv_train = torch.cat([model.extract_pv(b["images"]) for b in train]).double()
        pv_val = model.extract_pv(val[0]["images"]).double()
    assert ref.shape == pv_train.shape[1:]
    torch.testing.assert_close(ref, pv_train.mean(0))
    q = reconstruction_quality(model, val, names, reference=ref)
    target = pv_val[:, 0]
    mean_views = (pv_val.sum(1) - target) / 5
    sst = (target - ref[0]).square().sum()
    assert q[names[0]]["r2_mean_of_views"] == pytest.approx(
        float(1 - (mean_views - target).square().sum() / sst), abs=1e-9
    )
    assert q[names[0]]["zero_point"].startswith("training mean")
    with pytest.raises(ValueError, match="reference must be"):
        reconstruction_quality(model, val, names, reference=ref[:, :2])
    with pytest.raises(ValueError, match="no batch"):
        feature_mean(model, [])
