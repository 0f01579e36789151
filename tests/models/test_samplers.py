"""Tests of safemap_geo.models.samplers."""

from __future__ import annotations

import math

import pytest
import torch

from safemap_geo.geometry import CameraRig, ray_angles
from safemap_geo.models.panorama import panorama_layout
from safemap_geo.models.samplers import (
    ImageSampler,
    RaySampler,
    UniformSampler,
    build_sampler,
    vertical_fov_range,
)


def _layout(rig: CameraRig, missing: str, w: int, also_missing: tuple[str, ...] = ()):
    return panorama_layout(rig, missing, [n for n in rig.names if n != missing and n not in also_missing], w)


def _source(lay, rig: CameraRig, points: torch.Tensor):
    """(camera (M,), u (M,), v (M,)) image pixels that normalised panorama points (M, 2) come from."""
    t, w = lay.total_width, lay.width
    p = points[:, 0].double() * t
    col = p.floor().long().clamp(0, t - 1)
    cam = lay.camera[col]
    h_img, w_img = rig.image_size
    edge = lay.column[col].double() + (p - col.double())  # edge coordinate inside the source feature map
    u = edge / w * w_img - 0.5
    v = points[:, 1].double() * h_img - 0.5
    return cam, u, v


def test_image_sampler_mean_sigma_and_uniform_rows():
    rig = CameraRig.nuscenes((64, 176))
    lay = _layout(rig, "CAM_FRONT", 22)  # T = 110, centre 55
    s = ImageSampler(num_queries=2000, num_points=8, sigma=3.0, seed=1)
    pts = s(lay, 4)
    assert pts.shape == (2000, 8, 2)
    px = pts[..., 0] * lay.total_width
    assert abs(float(px.mean()) - 55.0) < 0.1
    assert abs(float(px.std()) - 3.0) < 0.1
    py = pts[..., 1]
    assert float(py.min()) >= 0 and float(py.max()) <= 1 and abs(float(py.mean()) - 0.5) < 0.01
    assert abs(float(py.std()) - math.sqrt(1 / 12)) < 0.01
    # other sigma
    s5 = ImageSampler(2000, 8, sigma=5.0, seed=1)
    assert abs(float((s5(lay, 4)[..., 0] * lay.total_width).std()) - 5.0) < 0.15


def test_image_sampler_deterministic_and_resample():
    lay = _layout(CameraRig.nuscenes(), "CAM_BACK", 8)
    a, b = ImageSampler(16, 4, seed=3), ImageSampler(16, 4, seed=3)
    assert torch.equal(a(lay, 2), b(lay, 2))
    assert not torch.equal(a(lay, 2), ImageSampler(16, 4, seed=4)(lay, 2))
    before = a(lay, 2).clone()
    a.resample()
    assert not torch.equal(before, a(lay, 2))
    # the draws are persistent buffers: a checkpoint restores the same points
    b.load_state_dict(a.state_dict())
    assert torch.equal(a(lay, 2), b(lay, 2))


def test_uniform_sampler_covers_the_panorama():
    lay = _layout(CameraRig.nuscenes(), "CAM_FRONT", 8)
    pts = UniformSampler(500, 8, seed=0)(lay, 4)
    assert pts.shape == (500, 8, 2)
    assert float(pts.min()) >= 0 and float(pts.max()) <= 1
    assert torch.allclose(pts.mean(dim=(0, 1)), torch.tensor([0.5, 0.5]), atol=0.02)


def test_ray_sampler_front_missing_lands_at_inner_edges_of_front_neighbours():
    rig = CameraRig.nuscenes((128, 352))
    w = 22
    lay = _layout(rig, "CAM_FRONT", w)
    s = RaySampler(rig, num_queries=8 * w, num_points=8, seed=0)
    pts = s(lay, 8).reshape(-1, 2)
    col = (pts[:, 0] * lay.total_width).floor().long().clamp(max=lay.total_width - 1)
    cam, src_col = lay.camera[col], lay.column[col]
    fl, fr = rig.index("CAM_FRONT_LEFT"), rig.index("CAM_FRONT_RIGHT")
    in_fl, in_fr = cam == fl, cam == fr
    assert float((in_fl | in_fr).float().mean()) > 0.95
    assert float(in_fl.float().mean()) > 0.35 and float(in_fr.float().mean()) > 0.35  # both sides
    # near the inner edges: the right edge of FRONT_LEFT, the left edge of FRONT_RIGHT
    assert float(src_col[in_fl].float().median()) >= 0.75 * (w - 1)
    assert float(src_col[in_fr].float().median()) <= 0.25 * (w - 1)
    # and in the panorama: around the centre seam
    assert abs(float(pts[:, 0].median()) - 0.5) < 0.05


def test_ray_sampler_follows_the_geometry_on_a_rig_subset():
    full = CameraRig.nuscenes((90, 160))
    rig = full.subset(["CAM_FRONT", "CAM_FRONT_LEFT", "CAM_BACK", "CAM_FRONT_RIGHT"])
    w = 40
    s = RaySampler(rig, num_queries=100, num_points=4, sigma_deg=40.0, seed=2)
    assert vertical_fov_range(rig).shape == (4, 2)
    for missing in ("CAM_FRONT", "CAM_FRONT_LEFT"):
        m = rig.index(missing)
        lay = _layout(rig, missing, w)
        pts = s(lay, 5).reshape(-1, 2)
        dirs = s.directions(m).reshape(-1, 3)
        cam, u, v = _source(lay, rig, pts)
        assert m not in cam.tolist()
        K = rig.intrinsics[cam]
        R = rig.ego_T_cam[cam, :3, :3]
        pix = torch.stack([u, v, torch.ones_like(u)], dim=-1)
        ray = torch.einsum("mij,mj->mi", R, torch.einsum("mij,mj->mi", torch.linalg.inv(K), pix))
        ray = ray / ray.norm(dim=-1, keepdim=True)
        cos = (ray * dirs).sum(-1).clamp(-1, 1)
        h_img, w_img = rig.image_size
        inside = (u > 0.01) & (u < w_img - 1.01) & (v > 0.01) & (v < h_img - 1.01)
        # points strictly inside an image are the directions that image sees, at the right pixel
        assert inside.float().mean() > 0.2
        assert torch.rad2deg(torch.acos(cos[inside])).max() < 0.1
        # the others sit on an image border (nearest image, pixel clamped)
        edge = ~inside
        on_border = (u[edge] < 0.02) | (u[edge] > w_img - 1.02) | (v[edge] < 0.02) | (v[edge] > h_img - 1.02)
        assert on_border.all()
        # azimuths follow N(az_m, 40 deg): the sampled directions do
        az, el = ray_angles(dirs)
        d_az = torch.remainder(az - rig.azimuths()[m] + 180.0, 360.0) - 180.0
        assert abs(float(d_az.std()) - 40.0) < 4.0
        lo, hi = vertical_fov_range(rig)[m]
        assert float(el.min()) >= float(lo) - 1e-4 and float(el.max()) <= float(hi) + 1e-4


def test_ray_sampler_default_sigma_is_half_hfov_and_points_are_cached():
    rig = CameraRig.nuscenes((64, 176))
    s = RaySampler(rig, 16, 2)
    assert torch.allclose(s.azimuth_sigma.double(), rig.fields_of_view()[:, 0] / 2, atol=1e-4)
    lay = _layout(rig, "CAM_BACK", 11)
    first = s(lay, 4)
    assert s(lay, 4) is first  # computed once per layout
    s.resample()
    assert not torch.equal(s(lay, 4), first)
    twin = RaySampler(rig, 16, 2)
    twin.load_state_dict(s.state_dict())
    assert torch.equal(twin(lay, 4), s(lay, 4))


def test_ray_sampler_small_sigma_on_an_overlapping_rig_is_the_image_sampler_analogue():
    # 4 cameras 90 deg apart with 110 deg fields of view overlap by 20 deg: with a small sigma every
    # direction is seen by a neighbour, within a few columns of the seam
    rig = CameraRig.from_yaws(["f", "l", "b", "r"], [0.0, 90.0, 180.0, -90.0], (32, 64), hfov_deg=110.0)
    lay = _layout(rig, "f", 32)
    pts = RaySampler(rig, 200, 4, sigma_deg=3.0, seed=0)(lay, 16).reshape(-1, 2)
    px = pts[:, 0] * lay.total_width
    assert float((px - lay.centre).abs().max()) < 16  # inside the two neighbours' inner halves
    assert float((px - lay.centre).abs().median()) < 6


def test_build_sampler_and_errors():
    rig = CameraRig.nuscenes((64, 176))
    assert build_sampler("mean", rig, 4, 2) is None
    assert isinstance(build_sampler("image", rig, 4, 2, sigma=1.0), ImageSampler)
    assert isinstance(build_sampler("uniform", rig, 4, 2), UniformSampler)
    assert isinstance(build_sampler("ray", rig, 4, 2, sigma_deg=10.0), RaySampler)
    with pytest.raises(ValueError, match="unknown G-PVR sampler"):
        build_sampler("gauss", rig, 4, 2)
    with pytest.raises(ValueError, match="sigma"):
        ImageSampler(4, 2, sigma=0.0)
    with pytest.raises(ValueError, match="sigma_deg"):
        RaySampler(rig, 4, 2, sigma_deg=-1.0)
    with pytest.raises(ValueError, match="positive"):
        UniformSampler(0, 2)
    small = CameraRig.from_yaws(["a", "b"], [0.0, 180.0], (8, 8))
    lay = _layout(rig, "CAM_FRONT", 4)
    with pytest.raises(ValueError, match="do not belong"):
        RaySampler(small, 4, 2)(lay, 2)
