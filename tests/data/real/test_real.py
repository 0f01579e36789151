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


def _blobs(width: int, height: int, centres, sigma: float) -> np.ndarray:
    """A grey image (H, W, 3) uint8 with a Gaussian blob at each pixel centre ``(u, v)`` of ``centres``."""
    u, v = np.meshgrid(np.arange(width), np.arange(height))
    img = np.zeros((height, width))
    for cu, cv in centres:
        img += 250.0 * np.exp(-((u - cu) ** 2 + (v - cv) ** 2) / (2 * sigma**2))
    return np.repeat(np.clip(img, 0, 255).round().astype(np.uint8)[..., None], 3, axis=-1)


def _centroid(img: np.ndarray, u: float, v: float, r: int = 6) -> tuple[float, float]:
    g = img[..., 0].astype(np.float64)
    u0, v0 = int(round(u)), int(round(v))
    patch = g[v0 - r : v0 + r + 1, u0 - r : u0 + r + 1]
    vv, uu = np.mgrid[v0 - r : v0 + r + 1, u0 - r : u0 + r + 1]
    return float((patch * uu).sum() / patch.sum()), float((patch * vv).sum() / patch.sum())


@pytest.mark.parametrize(
    "width, height, size", [(310, 410, (48, 64)), (412, 306, (60, 64)), (406, 300, (48, 80))]
)
def test_a_resized_and_padded_pattern_lands_where_k_says(tmp_path, width, height, size):
    """Blobs drawn at known pixels of a portrait / landscape image, fitted into ``size`` and padded: the
    camera matrix scaled by the returned per-axis scales maps each blob's ray onto where it lands."""
    K = np.array([[0.8 * width, 0.0, (width - 1) / 2], [0.0, 0.8 * width, (height - 1) / 2], [0, 0, 1]])
    rays = [(-0.35, -0.3), (0.35, 0.3), (0.35, -0.3), (-0.35, 0.3), (0.0, 0.0)]  # blobs far apart
    centres = [(K[0, 0] * a + K[0, 2], K[1, 1] * b + K[1, 2]) for a, b in rays]
    path = tmp_path / "pattern.jpg"
    path.write_bytes(
        cv2.imencode(
            ".jpg",
            _blobs(width, height, centres, 1.2 / fit_image(width, height, size)[0]),
            [cv2.IMWRITE_JPEG_QUALITY, 100],
        )[1].tobytes()
    )
    img, sx, sy = decode_image(path, width, height, size, pad=True)
    w, h = fit_image(width, height, size)[1:]
    assert (sx, sy) == (w / width, h / height) and img.shape[:2] == size
    Kn = scale_intrinsics(torch.tensor(K), torch.tensor(sx), torch.tensor(sy)).numpy()
    for a, b in rays:
        want = (Kn[0, 0] * a + Kn[0, 2], Kn[1, 1] * b + Kn[1, 2])
        got = _centroid(img, *want, r=6)  # 5 sigma: the blobs are 1.2 px wide (sigma) once fitted
        assert np.abs(np.subtract(got, want)).max() < 0.01, (got, want)
    exact = scale_intrinsics(torch.tensor(K), torch.tensor(w / width), torch.tensor(h / height)).numpy()
    np.testing.assert_allclose(Kn, exact, rtol=1e-5)
    one = fit_image(width, height, size)[0]  # the one fitting scale is not what the image holds
    wrong = scale_intrinsics(torch.tensor(K), torch.tensor(one), torch.tensor(one)).numpy()
    assert np.abs(wrong - exact).max() / exact[0, 0] > 1e-4
