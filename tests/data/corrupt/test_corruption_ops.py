import cv2
import numpy as np
import pytest
import torch

from safemap_geo.data.corrupt import ops
from safemap_geo.data.corrupt.ops import _blur_at


def test_plasma_fractal_range_determinism_and_smoothness():
    a = ops.plasma_fractal(64, 2.0, np.random.default_rng(0))
    b = ops.plasma_fractal(64, 2.0, np.random.default_rng(0))
    assert a.shape == (64, 64) and np.array_equal(a, b)
    assert np.isclose(a.min(), 0.0) and np.isclose(a.max(), 1.0)
    rough = ops.plasma_fractal(64, 1.05, np.random.default_rng(0))
    grad = lambda m: np.abs(np.diff(m, axis=1)).mean()  # noqa: E731
    assert grad(a) < grad(rough)  # larger decay -> smoother map
    with pytest.raises(ValueError, match="power of two"):
        ops.plasma_fractal(48, 2.0, np.random.default_rng(0))


def test_motion_blur_kernel():
    k = ops.motion_blur_kernel(5, 2.0, 0.0)
    assert np.isclose(k.sum(), 1.0)
    rows = np.flatnonzero(k.sum(axis=1))
    assert len(rows) == 1  # angle 0: a horizontal trail
    k90 = ops.motion_blur_kernel(5, 2.0, 90.0)
    assert len(np.flatnonzero(k90.sum(axis=0))) == 1
    with pytest.raises(ValueError):
        ops.motion_blur_kernel(3, 0.0, 0.0)


def test_motion_blur_preserves_flat_images():
    x = np.full((20, 30, 3), 0.4, np.float32)
    np.testing.assert_allclose(ops.motion_blur(x, 6, 3.0, 30.0), x, atol=1e-6)


def test_fog_and_snow_brighten_and_stay_in_range():
    rng = np.random.default_rng(0)
    x = (0.3 * np.ones((24, 40, 3))).astype(np.float32)
    f = ops.fog(x, 2.0, 2.0, rng)
    s = ops.snow(x, (0.55, 0.3, 4, 0.9, 12, 8, 0.7), rng)
    for y in (f, s):
        assert y.shape == x.shape and y.dtype == np.float32 and 0 <= y.min() and y.max() <= 1
    assert s.mean() > x.mean()  # whitened by the snow blend


def test_hsv_value_shift_black_and_clip():
    x = torch.tensor([[[[0.0]], [[0.0]], [[0.0]]], [[[0.8]], [[0.4]], [[0.2]]]])
    y = ops.hsv_value_shift(x, 0.5)
    torch.testing.assert_close(y[0].flatten(), torch.tensor([0.5, 0.5, 0.5]))
    torch.testing.assert_close(y[1].flatten(), torch.tensor([1.0, 0.5, 0.25]))


def test_posterize_bits():
    x = torch.linspace(0, 1, 256)
    assert len(torch.unique(ops.posterize(x, 3))) == 8
    with pytest.raises(ValueError, match="bits"):
        ops.posterize(x, 0)


def test_low_light_noise_statistics():
    x = np.full((64, 64, 3), 1.0, np.float32)
    x[0, 0] = 0.0
    y = ops.low_light(x, 0.5, 250.0, 0.012, np.random.default_rng(0))
    assert abs(float(y[1:].mean()) - 0.5) < 0.01
    assert 0.02 < float(y[1:].std()) < 0.08  # sqrt(0.5 / 250 + 0.012^2) = 0.045


@pytest.mark.parametrize(
    "n_in,n_out", [(900, 128), (1600, 352), (96, 32), (70, 32), (48, 32), (20, 50), (7, 7)]
)
def test_bilinear_taps_are_opencvs(n_in, n_out):
    a = np.random.default_rng(0).random((n_in, 4)).astype(np.float32)
    i0, i1, f = ops.bilinear_taps(n_in, n_out)
    assert i0.shape == i1.shape == f.shape == (n_out,) and (0 <= f).all() and (f < 1).all()
    mine = (1 - f)[:, None] * a[i0] + f[:, None] * a[i1]
    ref = cv2.resize(a, (4, n_out), interpolation=cv2.INTER_LINEAR)
    np.testing.assert_allclose(mine, ref, atol=2e-7)
    with pytest.raises(ValueError, match="sizes"):
        ops.bilinear_taps(0, 3)


def test_bilinear_mix_of_the_native_taps_is_the_loader_resize():
    native = np.random.default_rng(1).random((61, 97, 3)).astype(np.float32)
    (r0, r1, _), (c0, c1, _) = ops.bilinear_taps(61, 17), ops.bilinear_taps(97, 29)
    taps = np.stack([np.stack([native[r][:, c] for c in (c0, c1)]) for r in (r0, r1)])
    np.testing.assert_allclose(
        ops.bilinear_mix(taps, (61, 97), (17, 29)), ops.resize_bilinear(native, (17, 29)), atol=1e-6
    )
    with pytest.raises(ValueError, match="taps must be"):
        ops.bilinear_mix(taps[0], (61, 97), (17, 29))


@pytest.mark.parametrize("angle", [-135.0, -100.0, -45.0, 20.0])
def test_blur_at_reads_the_motion_blur_at_the_taps(angle):
    rng = np.random.default_rng(2)
    layer = (rng.random((60, 80)) > 0.8).astype(np.float32)
    rows, cols = rng.integers(0, 60, (2, 7)), rng.integers(0, 80, (2, 9))  # the border rows/columns included
    rows[0, 0], cols[1, 0] = 0, 79
    full = ops.motion_blur(layer, 12, 8, angle)
    got = _blur_at(layer, rows, cols, 12, 8, angle)
    for k in range(2):
        np.testing.assert_allclose(got[k], full[rows[k]][:, cols[k]], atol=1e-6)


def test_low_light_bilinear_is_the_native_low_light_resized():
    """Four independent native pixels mixed with the bilinear weights: at a 4x ratio every weight is 1/2, so
    the mean is one noisy pixel's and the standard deviation half of it, as the native image resized."""
    x = np.full((32, 48, 3), 0.8, np.float32)
    x[0, 0], x[0, 1] = 0.0, 1.0
    params = (0.5, 50.0, 0.02)
    one = ops.low_light(x, *params, np.random.default_rng(0))[2:]
    mixed = ops.low_light_bilinear(x, *params, np.random.default_rng(0), (128, 192))[2:]
    native = ops.low_light(ops.native_view(x, (128, 192)), *params, np.random.default_rng(1))
    resized = ops.resize_bilinear(native, (32, 48))[2:]
    for ref in (one, resized):
        assert abs(float(mixed.mean()) - float(ref.mean())) < 0.003
    assert abs(float(mixed.std()) * 2 / float(one.std()) - 1) < 0.05
    assert abs(float(mixed.std()) / float(resized.std()) - 1) < 0.05


def test_scaled_motion_blur_kernel_keeps_its_sum_and_shrinks():
    full = ops.motion_blur_kernel(20, 15, 30.0)
    small = ops.motion_blur_kernel(20, 15, 30.0, scale=(0.25, 0.25))
    assert np.isclose(small.sum(), 1.0) and small.shape[0] < full.shape[0]
    # the trail points along the angle (down-right in image rows/columns for 30 deg), as the reference reads
    # it
    ys, xs = np.nonzero(full)
    c = full.shape[0] // 2
    assert (xs - c).mean() > 0 and (ys - c).mean() > 0


def test_native_view_resizes_back():
    x = np.random.default_rng(0).random((16, 24, 3)).astype(np.float32)
    for native in ((64, 96), (37, 53)):  # ratios of 2 and more: the upsampling alone is exact
        np.testing.assert_allclose(ops.resize_bilinear(ops.native_view(x, native), (16, 24)), x, atol=1e-6)
        np.testing.assert_array_equal(ops.native_view(x, native, iterations=0), ops.resize_nearest(x, native))
    err = np.abs(ops.resize_bilinear(ops.native_view(x, (24, 36)), (16, 24)) - x).mean()
    assert (
        err
        < 0.5 * np.abs(ops.resize_bilinear(ops.native_view(x, (24, 36), iterations=0), (16, 24)) - x).mean()
    )


@pytest.mark.parametrize("shape,zoom", [((225, 400), 4), ((300, 534), 3), ((23, 17), 2), ((11, 9), 2.5)])
def test_linear_zoom_equals_scipy(shape, zoom):
    import scipy.ndimage

    a = np.random.default_rng(0).standard_normal(shape)
    np.testing.assert_allclose(
        ops.linear_zoom(a, zoom), scipy.ndimage.zoom(a, (zoom, zoom), order=1), atol=1e-12
    )
