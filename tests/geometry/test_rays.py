"""Tests of safemap_geo.geometry.rays."""

from __future__ import annotations

import pytest
import torch

from safemap_geo.geometry import (
    CameraRig,
    angles_to_directions,
    directions_to_pixels,
    pixel_rays,
    project_points,
    ray_angles,
)


def test_pixel_rays_unit_and_optical_axis():
    rig = CameraRig.from_yaws(["A", "B"], [0.0, 120.0], (9, 15))  # odd size: the centre cell is the axis
    rays = pixel_rays(rig)
    assert rays.shape == (2, 9, 15, 3)
    assert torch.allclose(rays.norm(dim=-1), torch.ones(2, 9, 15, dtype=rays.dtype))
    assert torch.allclose(rays[:, 4, 7], rig.ego_T_cam[:, :3, 2])
    az, el = ray_angles(rays[:, 4, 7])
    assert torch.allclose(az, rig.azimuths()) and torch.allclose(
        el, torch.zeros(2, dtype=el.dtype), atol=1e-12
    )
    # top rows look up, the left columns look left (larger azimuth)
    az_all, el_all = ray_angles(rays)
    assert (el_all[:, 0] > el_all[:, -1]).all() and (az_all[0, :, 0] > az_all[0, :, -1]).all()


def test_round_trip_pixel_ray_ground_pixel():
    rig = CameraRig.nuscenes((90, 160))
    h, w = 6, 10  # a stride-16 feature grid over a 90 x 160 image (non-integer stride vertically)
    rays = pixel_rays(rig, h, w)
    centres = rig.centres
    down = rays[..., 2] < -0.05
    t = -centres[:, None, None, 2] / rays[..., 2]
    ground = centres[:, None, None] + t[..., None] * rays
    j, i = torch.meshgrid(
        torch.arange(w, dtype=torch.float64), torch.arange(h, dtype=torch.float64), indexing="xy"
    )
    expected = torch.stack([(j + 0.5) * 160 / w - 0.5, (i + 0.5) * 90 / h - 0.5], dim=-1)
    checked = 0
    for n in range(len(rig)):
        pts = ground[n][down[n]]
        proj = project_points(pts, rig)
        assert torch.allclose(proj.uv[n], expected[down[n]], atol=1e-6)
        assert proj.valid[n].all()
        checked += len(pts)
    assert checked > 100


def test_ray_angles_and_inverse():
    az = torch.tensor([0.0, 90.0, -90.0, 180.0, 45.0, -135.0], dtype=torch.float64)
    el = torch.tensor([0.0, 10.0, -20.0, 0.0, 60.0, -89.0], dtype=torch.float64)
    d = angles_to_directions(az, el)
    assert torch.allclose(d.norm(dim=-1), torch.ones(6, dtype=torch.float64))
    az2, el2 = ray_angles(d * 3.0)
    assert torch.allclose(az2, az, atol=1e-9) and torch.allclose(el2, el, atol=1e-9)
    # -180 is reported as +180 (azimuth in (-180, 180])
    assert float(ray_angles(torch.tensor([[-1.0, -0.0, 0.0]]))[0][0]) == 180.0
    with pytest.raises(ValueError, match=r"rays must have shape \(\.\.\., 3\)"):
        ray_angles(torch.zeros(4, 2))


def test_directions_to_pixels_recovers_pixels():
    rig = CameraRig.nuscenes((90, 160))
    rays = pixel_rays(rig, 5, 8)  # (6, 5, 8, 3)
    # the centre column of each camera is seen by that camera and is nearest its optical axis
    d = rays[:, 2, 3:5].reshape(-1, 3)
    hit = directions_to_pixels(d, rig)
    assert hit.visible.all()
    assert hit.camera.tolist() == [c for c in range(6) for _ in range(2)]
    j = torch.tensor([3.0, 4.0], dtype=torch.float64).repeat(6)
    assert torch.allclose(hit.uv[:, 0], (j + 0.5) * 20 - 0.5, atol=1e-6)
    assert torch.allclose(hit.uv[:, 1], torch.full((12,), 2.5 * 18 - 0.5, dtype=torch.float64), atol=1e-6)


def test_directions_to_pixels_unseen_and_subset():
    rig = CameraRig.nuscenes((90, 160))
    front = torch.tensor([[1.0, 0.0, 0.0]], dtype=torch.float64)
    # without the front camera nobody sees straight ahead: nearest image is a front side camera, on its border
    hit = directions_to_pixels(front, rig, cameras=["CAM_FRONT_LEFT", "CAM_FRONT_RIGHT", "CAM_BACK"])
    assert not bool(hit.visible[0])
    name = rig.names[int(hit.camera[0])]
    assert name in ("CAM_FRONT_LEFT", "CAM_FRONT_RIGHT")
    u = float(hit.uv[0, 0])
    assert u == (159.0 if name == "CAM_FRONT_LEFT" else 0.0)
    # the zenith: nobody sees it; uv clamped inside the image, top row
    up = directions_to_pixels(torch.tensor([[0.0, 0.0, 1.0], [0.2, 0.0, -1.0]], dtype=torch.float64), rig)
    assert not up.visible.any()
    assert float(up.uv[0, 1]) == 0.0 and float(up.uv[1, 1]) == 89.0
    assert ((up.uv >= 0) & (up.uv <= torch.tensor([159.0, 89.0], dtype=torch.float64))).all()
    # a bool mask and indices select the same cameras
    mask = torch.tensor([False, True, True, True, False, False])
    a = directions_to_pixels(front, rig, cameras=mask)
    b = directions_to_pixels(front, rig, cameras=[1, 2, 3])
    c = directions_to_pixels(front, rig, cameras=torch.tensor([1, 2, 3]))
    assert torch.equal(a.camera, b.camera) and torch.equal(a.uv, b.uv) and torch.equal(a.camera, c.camera)
    # behind: the back camera is chosen among all
    back = directions_to_pixels(torch.tensor([[-1.0, 0.01, 0.0]], dtype=torch.float64), rig)
    assert rig.names[int(back.camera[0])] == "CAM_BACK" and bool(back.visible[0])


def test_directions_to_pixels_vectorised_matches_single():
    rig = CameraRig.argoverse2((64, 96))
    g = torch.Generator().manual_seed(3)
    d = angles_to_directions(
        torch.rand(40, generator=g) * 360 - 180, torch.randn(40, generator=g) * 15
    ).double()
    hit = directions_to_pixels(d, rig)
    for m in range(0, 40, 7):
        one = directions_to_pixels(d[m : m + 1], rig)
        assert int(one.camera[0]) == int(hit.camera[m]) and torch.allclose(one.uv[0], hit.uv[m])


@pytest.mark.parametrize(
    ("directions", "cameras", "message"),
    [
        (torch.zeros(2, 2), None, r"directions must have shape \(M, 3\)"),
        (torch.tensor([[0.0, 0.0, 0.0]]), None, "zero vector"),
        (torch.tensor([[float("nan"), 0.0, 0.0]]), None, "NaN or inf"),
        (torch.tensor([[1.0, 0.0, 0.0]]), ["CAM_SIDE"], "unknown camera 'CAM_SIDE'"),
        (torch.tensor([[1.0, 0.0, 0.0]]), [9], "unknown camera 9"),
        (torch.tensor([[1.0, 0.0, 0.0]]), torch.zeros(6, dtype=torch.bool), "selects no camera"),
        (torch.tensor([[1.0, 0.0, 0.0]]), torch.ones(3, dtype=torch.bool), r"shape \(6,\)"),
    ],
)
def test_directions_to_pixels_validation(directions, cameras, message):
    with pytest.raises(ValueError, match=message):
        directions_to_pixels(directions, CameraRig.nuscenes(), cameras=cameras)


def test_pixel_rays_validation():
    with pytest.raises(ValueError, match="grid size must be positive"):
        pixel_rays(CameraRig.nuscenes(), 0, 4)
