import numpy as np
import pytest
import torch

from safemap_geo.data.corrupt import ops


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


def test_area_samples():
    assert ops.area_samples((128, 192), (32, 48)) == 16.0
    assert (
        31.9 < 900 * 1600 / (128 * 352) < ops.area_samples((900, 1600), (128, 352)) < 40
    )  # fractional overlaps


def test_low_light_averaged_moments():
    x = np.full((64, 64, 3), 0.8, np.float32)
    x[0, 0] = 0.0
    x[0, 1] = 1.0
    one = ops.low_light(x, 0.5, 50.0, 0.02, np.random.default_rng(0))[2:]
    avg = ops.low_light_averaged(x, 0.5, 50.0, 0.02, np.random.default_rng(0), block=16.0)[2:]
    assert abs(float(avg.mean()) - float(one.mean())) < 0.003
    assert abs(float(avg.std()) * 4 / float(one.std()) - 1) < 0.1
    with pytest.raises(ValueError, match="block"):
        ops.low_light_averaged(x, 0.5, 50.0, 0.02, np.random.default_rng(0), block=0.5)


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
    np.testing.assert_allclose(ops.resize_area(ops.native_view(x, (64, 96)), (16, 24)), x, atol=1e-6)


@pytest.mark.parametrize("shape,zoom", [((225, 400), 4), ((300, 534), 3), ((23, 17), 2), ((11, 9), 2.5)])
def test_linear_zoom_equals_scipy(shape, zoom):
    import scipy.ndimage

    a = np.random.default_rng(0).standard_normal(shape)
    np.testing.assert_allclose(
        ops.linear_zoom(a, zoom), scipy.ndimage.zoom(a, (zoom, zoom), order=1), atol=1e-12
    )
