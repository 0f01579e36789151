"""Tests of safemap_geo.geometry.projection."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from safemap_geo.geometry import CameraRig, inside_image, project_points


def _points_around(seed: int = 0, num: int = 400) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    xy = (torch.rand(num, 2, generator=g, dtype=torch.float64) * 2 - 1) * torch.tensor(
        [40.0, 40.0], dtype=torch.float64
    )
    z = torch.rand(num, 1, generator=g, dtype=torch.float64) * 4 - 1
    return torch.cat([xy, z], dim=-1)


@pytest.mark.parametrize("preset", ["nuscenes", "argoverse2"])
def test_matches_cv2_project_points(preset):
    rig = getattr(CameraRig, preset)()
    pts = _points_around()
    proj = project_points(pts, rig)
    assert proj.uv.shape == (len(rig), len(pts), 2) and proj.valid.shape == (len(rig), len(pts))
    cam_T_ego = rig.cam_T_ego.numpy()
    for i, name in enumerate(rig.names):
        rvec, _ = cv2.Rodrigues(cam_T_ego[i, :3, :3])
        tvec = cam_T_ego[i, :3, 3]
        uv_cv, _ = cv2.projectPoints(pts.numpy(), rvec, tvec, rig.intrinsics[i].numpy(), np.zeros(5))
        uv_cv = uv_cv[:, 0, :]
        front = proj.depth[i].numpy() > 0.5
        assert front.sum() > 50, name
        err = np.abs(proj.uv[i].numpy()[front] - uv_cv[front]).max()
        assert err < 1e-3, f"{name}: {err}"
        assert proj.valid[i].sum() > 0, f"{name} sees no point"


def test_batched_equals_unbatched():
    rig = CameraRig.nuscenes((90, 160))
    pts = _points_around(1, 50).reshape(2, 25, 3)
    batched = project_points(pts, rig)
    assert batched.uv.shape == (2, 6, 25, 2) and batched.depth.shape == (2, 6, 25)
    for b in range(2):
        single = project_points(pts[b], rig)
        assert torch.allclose(batched.uv[b], single.uv) and torch.equal(batched.valid[b], single.valid)


def test_behind_and_at_camera_are_invalid_and_finite():
    rig = CameraRig.from_yaws(["F"], [0.0], (40, 80), height=1.5)
    pts = torch.tensor(
        [[10.0, 0.0, 1.5], [-10.0, 0.0, 1.5], [0.0, 0.0, 1.5], [0.0, 3.0, 1.5], [0.0005, 0.0, 1.5]],
        dtype=torch.float64,
        requires_grad=True,
    )
    proj = project_points(pts, rig)
    assert proj.valid[0].tolist() == [True, False, False, False, False]
    assert proj.depth[0, 1] < 0 and torch.isfinite(proj.uv).all()
    # principal point for a point straight ahead
    assert torch.allclose(proj.uv[0, 0], rig.intrinsics[0, :2, 2])
    proj.uv.sum().backward()
    assert torch.isfinite(pts.grad).all()


def test_image_border_convention():
    # hfov 90 over W = 80: f = 40, cx = 39.5, so a point 45 deg to the left lands on u = -0.5 exactly
    rig = CameraRig.from_yaws(["F"], [0.0], (40, 80), hfov_deg=90.0, height=0.0)
    left = project_points(torch.tensor([[10.0, 10.0, 0.0]], dtype=torch.float64), rig)
    right = project_points(torch.tensor([[10.0, -10.0, 0.0]], dtype=torch.float64), rig)
    assert abs(float(left.uv[0, 0, 0]) + 0.5) < 1e-9 and abs(float(right.uv[0, 0, 0]) - 79.5) < 1e-9
    # the image is the half-open [-0.5, W - 0.5) x [-0.5, H - 0.5)
    uv = torch.tensor([[-0.5, 0.0], [79.5, 0.0], [79.49, 39.49], [-0.51, 3.0], [3.0, -0.5], [3.0, 39.5]])
    assert inside_image(uv, (40, 80)).tolist() == [True, False, True, False, True, False]
    ys = torch.tensor([10.001, 9.999, -9.999, -10.001], dtype=torch.float64)
    near = project_points(torch.stack([torch.full_like(ys, 10.0), ys, torch.zeros_like(ys)], -1), rig)
    assert near.valid[0].tolist() == [False, True, True, False]


def test_gradcheck_points_and_calibration():
    base = CameraRig.from_yaws(["A", "B"], [0.0, 60.0], (20, 30), height=1.5)
    pts = torch.tensor(
        [[8.0, 1.0, 0.2], [6.0, 5.0, 0.0], [4.0, -1.0, 1.0]], dtype=torch.float64, requires_grad=True
    )
    K = base.intrinsics.clone().requires_grad_(True)
    T = base.ego_T_cam.clone().requires_grad_(True)

    def fn(p, k, t):
        out = project_points(p, CameraRig(base.names, k, t, base.image_size))
        return out.uv, out.depth

    assert torch.autograd.gradcheck(fn, (pts, K, T), eps=1e-6, atol=1e-6)


@pytest.mark.parametrize(
    ("points", "message"),
    [
        (torch.zeros(4, 2), r"shape \(P, 3\) or \(B, P, 3\)"),
        (torch.zeros(1, 2, 4, 3), r"shape \(P, 3\) or \(B, P, 3\)"),
        (torch.tensor([[0.0, float("nan"), 1.0]]), "NaN or inf"),
        (torch.zeros(3, 3, dtype=torch.long), "floating-point"),
    ],
)
def test_bad_points(points, message):
    with pytest.raises(ValueError, match=message):
        project_points(points, CameraRig.nuscenes())


def test_bad_rig():
    with pytest.raises(ValueError, match="rig must be a CameraRig"):
        project_points(torch.zeros(2, 3), object())
