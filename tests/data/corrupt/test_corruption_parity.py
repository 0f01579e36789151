"""Parity of the corruptions with the reference implementations (``imagecorruptions`` and MapBench's generator
code): pixel-equal where the random stream can be shared, the same strength statistics where it cannot, and
the same view-drop rates over many draws. Small images where the math allows; a few native-size checks."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
import torch

from safemap_geo.data.corrupt import ops
from safemap_geo.data.corrupt.mapbench import (
    PARAMETERS,
    SEVERITIES,
    _sample_rng,
    camera_crash_views,
    corrupt,
    frame_lost_mask,
    parameters,
    strength,
)


def _load_reference():
    spec = importlib.util.spec_from_file_location(
        "corruption_reference", Path(__file__).with_name("corruption_reference.py")
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)  # imports imagecorruptions with its shims
    return module


R = _load_reference()


def _u8(x: np.ndarray) -> np.ndarray:
    return np.round(x * 255).astype(np.uint8)


def _t(x: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(x)).permute(2, 0, 1)[None]


def _np(t: torch.Tensor) -> np.ndarray:
    return t[0].permute(1, 2, 0).numpy()


@pytest.fixture(scope="module")
def view():
    return _u8(R.scene(64, 96))


@pytest.mark.parametrize("sev,level", list(zip(SEVERITIES, R.LEVELS["brightness"])))
def test_brightness_pixel_equal(view, sev, level):
    ours = ops.hsv_value_shift(
        torch.from_numpy(view / 255.0).permute(2, 0, 1), float(PARAMETERS["brightness"][sev])
    )
    np.testing.assert_allclose(
        ours.permute(1, 2, 0).numpy(), R.reference("brightness", view, level), atol=1e-9
    )


@pytest.mark.parametrize("sev,level", list(zip(SEVERITIES, R.LEVELS["fog"])))
def test_fog_pixel_equal_with_the_same_random_stream(view, sev, level, monkeypatch):
    monkeypatch.setattr(np.random, "uniform", np.random.default_rng(5).uniform)
    ref = R.reference("fog", view, level)
    t, sm = PARAMETERS["fog"][sev]
    ours = ops.fog((view / 255.0).astype(np.float32), t, sm, np.random.default_rng(5))
    np.testing.assert_allclose(ours, ref, atol=2e-6)


@pytest.mark.parametrize("angle", [-40.0, 0.0, 17.0, 45.0])
@pytest.mark.parametrize("sev,level", list(zip(SEVERITIES, R.LEVELS["motion_blur"])))
def test_motion_blur_equal(view, sev, level, angle, monkeypatch):
    monkeypatch.setattr(np.random, "uniform", lambda *a, **k: angle)
    ref = R.reference("motion_blur", view, level)
    r, s = PARAMETERS["motion_blur"][sev]
    ours = ops.motion_blur((view / 255.0).astype(np.float32), r, s, angle)
    np.testing.assert_allclose(ours, ref, atol=2e-6)


@pytest.mark.parametrize("sev,level", list(zip(SEVERITIES, R.LEVELS["snow"])))
def test_snow_equal_with_the_same_random_stream(view, sev, level, monkeypatch):
    p = PARAMETERS["snow"][sev]
    h, w = view.shape[:2]
    g = np.random.default_rng(3)  # ours draws the centre crop's noise, then the angle
    ch, cw = int(np.ceil(h / p[2])), int(np.ceil(w / p[2]))
    crop = g.standard_normal((ch, cw))
    angle = g.uniform(-135.0, -45.0)
    full = np.zeros((h, w))
    full[(h - ch) // 2 : (h - ch) // 2 + ch, (w - cw) // 2 : (w - cw) // 2 + cw] = crop
    monkeypatch.setattr(np.random, "normal", lambda size, loc, scale: loc + scale * full)
    monkeypatch.setattr(np.random, "uniform", lambda *a, **k: angle)
    ref = R.reference("snow", view, level)
    ours = ops.snow((view / 255.0).astype(np.float32), p, np.random.default_rng(3))
    diff = np.abs(ours - ref)
    assert diff.max() <= 1.5 / 255  # one 8-bit rounding step of the flake layer, where float sums tie
    assert (diff > 1e-5).mean() < 0.01


def _mean_strength(fn, n):
    """Mean statistics over ``n`` draws, and ``mean_shift_se``: the standard error of the mean shift."""
    stats = [fn(i) for i in range(n)]
    out = {k: float(np.mean([s[k] for s in stats])) for k in stats[0]}
    for k in ("ssim", "mean_shift"):
        out[f"{k}_se"] = float(np.std([s[k] for s in stats]) / np.sqrt(n))
    return out


def _close(got, ref, key, tol):
    """|got - ref| within ``tol`` or 3 standard errors of the difference of the two means (fog varies
    much)."""
    se = np.hypot(got[f"{key}_se"], ref[f"{key}_se"])
    return abs(got[key] - ref[key]) < max(tol, 3 * se)


@pytest.mark.parametrize("sev,level", list(zip(SEVERITIES, R.LOW_LIGHT_LEVELS)))
def test_low_light_matches_the_reference_strength(view, sev, level):
    """The reference's own low light (MapBench code) vs ours, at the image's size and averaged down 4x4."""
    x = view / 255.0
    ref = strength(x, R.low_light(view, level, np.random.default_rng(1)))
    ours = _np(corrupt(_t(x.astype(np.float32)), "low_light", sev, seed=1)[0])
    got = strength(x, ours)
    assert abs(got["mean_shift"] - ref["mean_shift"]) < 0.003
    assert abs(got["ssim"] - ref["ssim"]) < 0.02
    assert abs(got["hf_energy"] / ref["hf_energy"] - 1) < 0.1
    small = R.scene(32, 48)  # native 128 x 192: 16 native pixels per pixel
    ref = strength(small, R.at_native("low_light", small, (128, 192), level))
    got = strength(small, _np(corrupt(_t(small), "low_light", sev, seed=2, native_size=(128, 192))[0]))
    assert abs(got["mean_shift"] - ref["mean_shift"]) < 0.003
    assert abs(got["ssim"] - ref["ssim"]) < 0.02
    assert abs(got["hf_energy"] / ref["hf_energy"] - 1) < 0.15


# (view size, native size 4x, draws averaged, SSIM and mean-shift tolerances): fog varies most between draws
_SCALED = {
    "snow": ((36, 60), (144, 240), 3, 0.04, 0.02),
    "fog": ((24, 40), (96, 160), 8, 0.03, 0.02),
    "motion_blur": ((48, 80), (192, 320), 2, 0.03, 0.01),
}


@pytest.mark.parametrize("name", list(_SCALED))
def test_scaled_matches_the_reference_at_native_size(name, monkeypatch):
    """Corrupting a small view with scaled parameters ~ the reference at a 4x native size, area-resized."""
    size, native, n, tol_ssim, tol_mean = _SCALED[name]
    small = R.scene(*size)
    for sev, level in zip(SEVERITIES, R.LEVELS[name]):

        def ref_draw(k, sev=sev, level=level):
            np.random.seed(k)  # the reference draws from numpy's global stream
            if name == "motion_blur":  # the same blur direction as ours draws for sample k
                angle = _sample_rng(0, name, sev, "test", k).uniform(-45.0, 45.0)
                monkeypatch.setattr(np.random, "uniform", lambda *a, **kw: angle)
            return strength(small, R.at_native(name, small, native, level))

        ref = _mean_strength(ref_draw, n)
        got = _mean_strength(
            lambda k, sev=sev: strength(
                small, _np(corrupt(_t(small), name, sev, seed=0, index=k, native_size=native)[0])
            ),
            n,
        )
        assert _close(got, ref, "ssim", tol_ssim), (sev, got, ref)
        assert _close(got, ref, "mean_shift", tol_mean), (sev, got, ref)
        assert abs(got["hf_energy"] / ref["hf_energy"] - 1) < 0.3, (sev, got, ref)


def test_scaled_snow_is_the_native_snow_resized():
    """The same flakes (one random stream): made at the native taps = made on the native view and resized."""
    small = R.scene(36, 60)
    for sev in SEVERITIES:
        a = corrupt(_t(small), "snow", sev, seed=4, native_size=(144, 240))[0]
        b = corrupt(_t(small), "snow", sev, seed=4, native_size=(144, 240), resolution="native")[0]
        diff = (a - b).abs()
        assert float(diff.max()) <= 1.5 / 255 and float((diff > 1e-5).float().mean()) < 0.01  # 8-bit ties


def test_color_quant_scaled_is_the_reference_at_native_size():
    """Posterized at the native size and resized by the loader: each pixel's taps lie in its own block of the
    native view, so the pointwise posterize of the view is exact."""
    small = R.scene(36, 60)
    for sev, level in zip(SEVERITIES, R.LEVELS["color_quant"]):
        ref = R.at_native("color_quant", small, (144, 240), level)
        ours = _np(corrupt(_t(small), "color_quant", sev, native_size=(144, 240))[0])
        np.testing.assert_allclose(ours, ref, atol=1e-6)


# draws averaged per corruption at 900 x 1600 -> 128 x 352 (fog's random map varies most between draws)
_DRAWS = {"brightness": 1, "color_quant": 1, "low_light": 1, "snow": 1, "motion_blur": 2, "fog": 6}


@pytest.mark.slow
@pytest.mark.parametrize("name", list(_DRAWS))
def test_every_corruption_at_nuscenes_size_within_0_05_ssim(name, monkeypatch):
    """MapBench's pipeline on a 900 x 1600 image (the road-like view rendered at that size, its texture
    included) against the scaled corruption of its loader resize to 128 x 352: SSIM to the clean view within
    0.05 at every severity (fog: or 3 standard errors of the difference of the means)."""
    native, size = (900, 1600), (128, 352)
    native_img = R.scene(*native)
    clean = R.loader_resize(native_img, size)
    n = _DRAWS[name]
    for sev, level in zip(SEVERITIES, R.LEVELS[name]):

        def ref_draw(k, sev=sev, level=level):
            np.random.seed(k)
            if name == "motion_blur":  # the same blur direction as ours draws for sample k
                angle = _sample_rng(0, name, sev, "test", k).uniform(-45.0, 45.0)
                monkeypatch.setattr(np.random, "uniform", lambda *a, **kw: angle)
            return strength(clean, R.from_native(name, native_img, size, level))

        ref = _mean_strength(ref_draw, n)
        got = _mean_strength(
            lambda k, sev=sev: strength(
                clean, _np(corrupt(_t(clean), name, sev, index=k, native_size=native)[0])
            ),
            n,
        )
        assert _close(got, ref, "ssim", 0.05), (name, sev, got, ref)
        assert _close(got, ref, "mean_shift", 0.02), (name, sev, got, ref)


def test_camera_crash_draws_like_the_reference():
    """mapbench_code: 2 / 4 / 5 draws with replacement; mean distinct dropped cameras as the reference's."""
    legacy = np.random.RandomState(0)
    for sev, k in zip(SEVERITIES, (2, 4, 5)):
        ref = np.mean([len(set(legacy.choice(6, size=k))) for _ in range(4000)])
        ours = np.mean([len(camera_crash_views(6, sev, seed=s)) for s in range(1500)])
        assert abs(ours - ref) < 0.08, (sev, ours, ref)
        assert abs(ours - 6 * (1 - (5 / 6) ** k)) < 0.08
        table = {len(camera_crash_views(6, sev, seed=s, protocol="mapbench_table")) for s in range(50)}
        assert table == {k}


def test_frame_lost_rate_like_the_reference():
    legacy = np.random.RandomState(0)
    for sev, k in zip(SEVERITIES, (2, 4, 5)):
        ref = np.mean(legacy.rand(20000) < k / 6)
        ours = np.mean(
            [(~frame_lost_mask(6, sev, seed=0, index=i)).float().mean().item() for i in range(3000)]
        )
        assert abs(ours - ref) < 0.02, (sev, ours, ref)


def test_protocols_differ_where_the_code_and_table_do():
    assert [parameters("color_quant", s) for s in SEVERITIES] == [4, 3, 2]  # bits = 5 - generator level 1/2/3
    assert [parameters("color_quant", s, "mapbench_table") for s in SEVERITIES] == [5, 4, 3]
    assert [parameters("low_light", s)[0] for s in SEVERITIES] == [0.4, 0.3, 0.2]
    assert [parameters("low_light", s, "mapbench_table")[0] for s in SEVERITIES] == [0.5, 0.4, 0.3]
    assert parameters("fog", "hard", "mapbench_table") == parameters("fog", "hard")
    with pytest.raises(ValueError, match="valid protocols"):
        parameters("fog", "hard", "robobev")
