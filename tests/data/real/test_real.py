"""Shared pieces of the real-data loaders: JPEG checks, reduced decoding, fitting, the cached index."""

from __future__ import annotations

import time

import cv2
import numpy as np
import pytest
import torch

from safemap_geo.data.real.base import load_or_build_index, matrix_quaternion, pose_matrix
from safemap_geo.data.real.images import check_jpeg, decode_image, fit_image
from safemap_geo.geometry import CameraRig, scale_intrinsics


@pytest.fixture()
def jpeg(tmp_path):
    x = np.linspace(0, 255, 160, dtype=np.float64)
    img = np.stack([np.tile(x, (96, 1)), np.tile(x[::-1], (96, 1)), np.full((96, 160), 90.0)], -1).astype(
        np.uint8
    )
    path = tmp_path / "a.jpg"
    path.write_bytes(cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 98])[1].tobytes())
    return path, img[..., ::-1]  # the file holds BGR; decode_image returns RGB


def test_check_jpeg(jpeg, tmp_path):
    path, _ = jpeg
    assert check_jpeg(path) is None
    assert check_jpeg(tmp_path / "none.jpg") == "missing"
    bad = tmp_path / "bad.jpg"
    bad.write_bytes(path.read_bytes()[:50])
    assert check_jpeg(bad) == "corrupt"


def test_reduced_decoding_matches_full_decoding(jpeg):
    path, rgb = jpeg
    img, sx, sy = decode_image(path, 160, 96, (24, 40))  # reduction 4 (40 x 24 exactly)
    ref = cv2.resize(rgb, (40, 24), interpolation=cv2.INTER_AREA)
    assert img.shape == (24, 40, 3) and (sx, sy) == (0.25, 0.25)
    assert np.abs(img.astype(float) - ref).mean() < 3.0
    with pytest.raises(ValueError, match="decoded size 160x96 .* the index says 320x96"):
        decode_image(path, 320, 96, (24, 40))


def test_fit_and_pad(jpeg):
    path, _ = jpeg
    assert fit_image(1550, 2048, (192, 256)) == pytest.approx((0.09375, 145, 192))
    img, sx, sy = decode_image(path, 160, 96, (48, 48), pad=True)  # 160 x 96 -> 48 x 29, padded below
    assert (sx, sy) == pytest.approx((48 / 160, 29 / 96)) and img.shape == (48, 48, 3)  # one scale a side
    assert img[29:].max() == 0 and img[:29].mean() > 20


def test_scale_intrinsics_is_rig_resizing():
    rig = CameraRig.nuscenes()
    torch.testing.assert_close(
        scale_intrinsics(rig.intrinsics, 0.22, 0.1422), rig.resized(128, 352).intrinsics, atol=0.2, rtol=1e-3
    )
    K = scale_intrinsics(rig.intrinsics, 0.5, 0.5)
    assert float(K[0, 0, 2]) == pytest.approx((float(rig.intrinsics[0, 0, 2]) + 0.5) * 0.5 - 0.5)


def test_quaternion_round_trip():
    T = pose_matrix([0.9, 0.1, -0.3, 0.2], [1.0, -2.0, 0.5])
    np.testing.assert_allclose(pose_matrix(matrix_quaternion(T), T[:3, 3]), T, atol=1e-12)
    with pytest.raises(ValueError, match="quaternion"):
        pose_matrix([0, 0, 0, 0], [0, 0, 0])


def test_index_rebuilt_only_when_a_source_changes(tmp_path):
    src = tmp_path / "table.json"
    src.write_text("[]")
    calls = []

    def build():
        calls.append(1)
        return {"samples": [len(calls)]}

    key = {"format": "x", "split": "val"}
    assert load_or_build_index(tmp_path / "c", key, [src], build)["samples"] == [1]
    assert load_or_build_index(tmp_path / "c", key, [src], build)["samples"] == [1] and len(calls) == 1
    time.sleep(0.01)
    src.write_text("[1]")
    assert load_or_build_index(tmp_path / "c", key, [src], build)["samples"] == [2]
    assert len(list((tmp_path / "c" / "index").glob("x-val-*.json"))) == 2
