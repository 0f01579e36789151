"""Tests of safemap_geo.geometry.covisibility."""

from __future__ import annotations

import math

import pytest
import torch

from safemap_geo.geometry import CameraRig, ground_covisibility, ground_points

SIZE, STRIDE, FEAT = (32, 64), 4, (8, 16)


def _two_cameras(translations=None) -> CameraRig:
    """Level cameras looking at azimuths 0 and 60 deg, 90 deg wide: they share the wedge 15..45 deg."""
    return CameraRig.from_yaws(["A", "B"], [0.0, 60.0], SIZE, hfov_deg=90.0, translations=translations)


def _brute_force(yaws, centres, max_range, min_depth=0.1):
    """Covisibility by hand: pinhole maths on plain floats, one pixel at a time."""
    h_img, w_img = SIZE
    f = (w_img / 2) / math.tan(math.radians(45.0))
    cx, cy = (w_img - 1) / 2, (h_img - 1) / 2

    def axes(yaw):
        y = math.radians(yaw)
        return (math.sin(y), -math.cos(y), 0.0), (0.0, 0.0, -1.0), (math.cos(y), math.sin(y), 0.0)

    def dot(a, b):
        return sum(x * y for x, y in zip(a, b))

    n, (h, w) = len(yaws), FEAT
    out = torch.zeros(n, n, h, w, dtype=torch.bool)
    for m in range(n):
        right, down, fwd = axes(yaws[m])
        for i in range(h):
            for j in range(w):
                u, v = (j + 0.5) * STRIDE - 0.5, (i + 0.5) * STRIDE - 0.5
                a, b = (u - cx) / f, (v - cy) / f
                d = [a * r + b * dn + fw for r, dn, fw in zip(right, down, fwd)]
                if d[2] >= 0:
                    continue  # at or above the horizon
                t = -centres[m][2] / d[2]
                p = [centres[m][k] + t * d[k] for k in range(3)]
                if math.hypot(p[0], p[1]) > max_range:
                    continue
                for k in range(n):
                    if k == m:
                        continue
                    rk, dk, fk = axes(yaws[k])
                    q = [p[c] - centres[k][c] for c in range(3)]
                    z = dot(q, fk)
                    if z <= min_depth:
                        continue
                    uk, vk = f * dot(q, rk) / z + cx, f * dot(q, dk) / z + cy
                    out[m, k, i, j] = -0.5 <= uk < w_img - 0.5 and -0.5 <= vk < h_img - 0.5
    return out


def test_shared_wedge_of_two_cameras_at_one_centre():
    rig = _two_cameras()
    cov = ground_covisibility(rig, FEAT, STRIDE, max_range=1e3)
    assert cov.shape == (2, 2, *FEAT) and cov.dtype == torch.bool
    # camera A's columns: azimuth atan((cx - u) / f); B sees azimuths 15..105 deg
    f, cx = 32.0, 31.5
    az = [math.degrees(math.atan((cx - ((j + 0.5) * STRIDE - 0.5)) / f)) for j in range(FEAT[1])]
    below = (torch.arange(FEAT[0]) * STRIDE + STRIDE / 2 - 0.5) > 15.5
    row = FEAT[0] // 2  # the first row below the horizon: its ground point is near the horizon of both
    assert bool(below[row]) and not bool(below[row - 1])
    for j, a in enumerate(az):
        assert bool(cov[0, 1, row, j]) == (a > 15.0), (j, a)
    # and by symmetry camera B's right-hand columns (azimuth 60 + ... < 45) see A's ground
    for j, a in enumerate(az):
        assert bool(cov[1, 0, row, j]) == (a < -15.0), (j, a)


@pytest.mark.parametrize("max_range", [8.0, 1e3])
def test_matches_a_pixel_by_pixel_computation_with_offset_centres(max_range):
    centres = [(1.0, 0.0, 1.5), (0.4, 0.6, 1.2)]
    rig = _two_cameras(translations=centres)
    cov = ground_covisibility(rig, FEAT, STRIDE, max_range=max_range)
    expected = _brute_force([0.0, 60.0], centres, max_range)
    assert torch.equal(cov, expected)
    assert cov.any()  # the test covers some pixels


def test_pixels_above_the_horizon_are_never_covered():
    rig = CameraRig.nuscenes((32, 96))
    cov = ground_covisibility(rig, (8, 24), 4, max_range=1e4)
    _, hits = ground_points(rig, (8, 24), 4, max_range=1e4)
    from safemap_geo.geometry import pixel_rays

    up = pixel_rays(rig, 8, 24)[..., 2] >= 0
    assert up.any() and not (hits & up).any()
    assert not cov.any(dim=1)[up].any()
    assert cov.any()  # neighbouring nuScenes cameras overlap


def test_a_camera_never_covers_itself():
    rig = CameraRig.nuscenes((32, 96))
    cov = ground_covisibility(rig, (8, 24), 4)
    for m in range(len(rig)):
        assert not cov[m, m].any()
    # a rig of one camera covers nothing
    single = CameraRig.from_yaws(["A"], [0.0], SIZE)
    assert not ground_covisibility(single, FEAT, STRIDE).any()


def test_range_limits_the_ground_points():
    rig = _two_cameras()
    points, hits = ground_points(rig, FEAT, STRIDE, max_range=5.0)
    assert torch.allclose(points[..., 2], torch.zeros_like(points[..., 2]))
    assert (points[..., :2].norm(dim=-1)[hits] <= 5.0).all()
    near = ground_covisibility(rig, FEAT, STRIDE, max_range=5.0)
    far = ground_covisibility(rig, FEAT, STRIDE, max_range=1e3)
    assert not (near & ~far).any() and (far & ~near).any()


def test_bad_arguments_are_named():
    rig = _two_cameras()
    with pytest.raises(ValueError, match="stride-4 feature map"):
        ground_covisibility(rig, (7, 16), STRIDE)
    with pytest.raises(ValueError, match="max_range"):
        ground_covisibility(rig, FEAT, STRIDE, max_range=0.0)
    with pytest.raises(ValueError, match="min_depth"):
        ground_covisibility(rig, FEAT, STRIDE, min_depth=-1.0)
    with pytest.raises(ValueError, match="rig must be a CameraRig"):
        ground_covisibility("rig", FEAT, STRIDE)
