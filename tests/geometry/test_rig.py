"""Tests of safemap_geo.geometry.rig (CameraRig)."""

from __future__ import annotations

import math

import pytest
import torch

from safemap_geo.geometry import CameraRig

NUSC_NAMES = ("CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_FRONT_LEFT", "CAM_BACK", "CAM_BACK_LEFT", "CAM_BACK_RIGHT")


def _two_cams(**overrides):
    rig = CameraRig.from_yaws(["A", "B"], [0.0, 90.0], (20, 40))
    args = {
        "names": rig.names,
        "intrinsics": rig.intrinsics.clone(),
        "ego_T_cam": rig.ego_T_cam.clone(),
        "image_size": rig.image_size,
    }
    args.update(overrides)
    return args


def test_nuscenes_preset_layout():
    rig = CameraRig.nuscenes()
    assert rig.names == NUSC_NAMES
    assert rig.intrinsics.shape == (6, 3, 3) and rig.ego_T_cam.shape == (6, 4, 4)
    assert rig.image_size == (900, 1600)
    az = dict(zip(rig.names, rig.azimuths().tolist()))
    assert abs(az["CAM_FRONT"]) < 3 and abs(abs(az["CAM_BACK"]) - 180) < 3
    assert 50 < az["CAM_FRONT_LEFT"] < 60 and -60 < az["CAM_FRONT_RIGHT"] < -50
    assert 100 < az["CAM_BACK_LEFT"] < 115 and -115 < az["CAM_BACK_RIGHT"] < -100
    heights = rig.centres[:, 2]
    assert ((heights > 1.4) & (heights < 1.7)).all()
    fov = dict(zip(rig.names, rig.fields_of_view()[:, 0].tolist()))
    assert 60 < fov["CAM_FRONT"] < 68 and 85 < fov["CAM_BACK"] < 100


def test_nuscenes_optical_axes_are_level():
    rig = CameraRig.nuscenes()
    z_axis = rig.ego_T_cam[:, :3, 2]
    assert (z_axis[:, 2].abs() < 0.05).all()  # nearly horizontal
    y_axis = rig.ego_T_cam[:, :3, 1]
    assert (y_axis[:, 2] < -0.99).all()  # image down = ego down


def test_argoverse2_preset():
    rig = CameraRig.argoverse2()
    assert len(rig) == 7 and rig.image_size == (1550, 2048)
    assert rig.ring_order()[len(rig) // 2] == "ring_front_center"


def test_ring_order_and_neighbours():
    rig = CameraRig.nuscenes()
    assert rig.ring_order() == (
        "CAM_BACK",
        "CAM_BACK_LEFT",
        "CAM_FRONT_LEFT",
        "CAM_FRONT",
        "CAM_FRONT_RIGHT",
        "CAM_BACK_RIGHT",
    )
    assert rig.neighbours("CAM_FRONT") == ("CAM_FRONT_LEFT", "CAM_FRONT_RIGHT")
    assert rig.neighbours("CAM_BACK") == ("CAM_BACK_RIGHT", "CAM_BACK_LEFT")
    assert rig.angular_distance("CAM_FRONT")[rig.index("CAM_BACK")] > 175


def test_resized_scales_pixels_under_centre_convention():
    rig = CameraRig.nuscenes()
    small = rig.resized(450, 400)
    K, Ks = rig.intrinsics[0], small.intrinsics[0]
    # a pixel (u, v) maps to ((u + 0.5) * s - 0.5): check through the principal point and a focal step
    assert math.isclose(float(Ks[0, 2]), (float(K[0, 2]) + 0.5) * 0.25 - 0.5, rel_tol=1e-12)
    assert math.isclose(float(Ks[1, 2]), (float(K[1, 2]) + 0.5) * 0.5 - 0.5, rel_tol=1e-12)
    assert math.isclose(float(Ks[0, 0]), float(K[0, 0]) * 0.25) and math.isclose(
        float(Ks[1, 1]), float(K[1, 1]) * 0.5
    )
    assert small.image_size == (450, 400)
    assert torch.equal(small.ego_T_cam, rig.ego_T_cam)
    assert CameraRig.nuscenes((450, 400)).fingerprint() == small.fingerprint()


def test_subset_to_index_fingerprint():
    rig = CameraRig.nuscenes()
    sub = rig.subset(["CAM_BACK", "CAM_FRONT"])
    assert sub.names == ("CAM_BACK", "CAM_FRONT")
    assert torch.equal(sub.intrinsics[0], rig.intrinsics[3])
    assert rig.index("CAM_BACK") == 3
    with pytest.raises(ValueError, match="unknown camera 'CAM_SIDE'"):
        rig.subset(["CAM_SIDE"])
    f32 = rig.to(dtype=torch.float32)
    assert f32.intrinsics.dtype == torch.float32
    assert rig.fingerprint() == CameraRig.nuscenes().fingerprint()
    assert rig.fingerprint() != sub.fingerprint()
    inv = rig.cam_T_ego @ rig.ego_T_cam
    assert torch.allclose(inv, torch.eye(4, dtype=inv.dtype).expand_as(inv), atol=1e-12)


def test_from_yaws_field_of_view():
    rig = CameraRig.from_yaws(["A"], [30.0], (40, 80), hfov_deg=90.0)
    assert abs(float(rig.fields_of_view()[0, 0]) - 90.0) < 1e-9
    assert abs(float(rig.azimuths()[0]) - 30.0) < 1e-9


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"intrinsics": torch.eye(3).expand(3, 3, 3)}, r"intrinsics must have shape \(2, 3, 3\)"),
        ({"ego_T_cam": torch.eye(4)[None]}, r"ego_T_cam must have shape \(2, 4, 4\)"),
        ({"image_size": (0, 40)}, "image_size must be positive"),
        ({"image_size": (20, -1)}, "image_size must be positive"),
        ({"names": ("A", "A")}, "names must be unique"),
        ({"names": ()}, "at least one camera"),
    ],
)
def test_validation_shapes_and_size(overrides, message):
    with pytest.raises(ValueError, match=message):
        CameraRig(**_two_cams(**overrides))


def test_validation_names_the_camera():
    args = _two_cams()
    K = args["intrinsics"]
    K[1, 0, 2] = float("nan")
    with pytest.raises(ValueError, match="camera 'B': intrinsics contain NaN or inf"):
        CameraRig(**args)
    args = _two_cams()
    args["ego_T_cam"][0, 1, 3] = float("inf")
    with pytest.raises(ValueError, match="camera 'A': ego_T_cam contains NaN or inf"):
        CameraRig(**args)
    args = _two_cams()
    args["intrinsics"][1, 1, 1] = -5.0
    with pytest.raises(ValueError, match="camera 'B': focal lengths must be positive"):
        CameraRig(**args)
    args = _two_cams()
    args["ego_T_cam"][0, :3, :3] *= 1.1
    with pytest.raises(ValueError, match="camera 'A': ego_T_cam rotation is not orthonormal"):
        CameraRig(**args)
    args = _two_cams()
    args["ego_T_cam"][1, :3, 0] *= -1.0
    with pytest.raises(ValueError, match="camera 'B': ego_T_cam rotation has det -1"):
        CameraRig(**args)
    args = _two_cams()
    args["ego_T_cam"][1, 3, 0] = 1.0
    with pytest.raises(ValueError, match="camera 'B': ego_T_cam last row"):
        CameraRig(**args)
