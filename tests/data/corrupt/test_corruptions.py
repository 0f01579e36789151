import numpy as np
import pytest
import torch

from safemap_geo.data.corrupt.mapbench import (
    CORRUPTIONS,
    PARAMETERS,
    SEVERITIES,
    camera_crash_views,
    corrupt,
    drop_views,
    frame_lost_mask,
    random_view_mask,
)


@pytest.fixture(scope="module")
def images():
    g = torch.Generator().manual_seed(0)
    base = torch.rand(6, 3, 1, 1, generator=g) * 0.6 + 0.2
    ramp = torch.linspace(0, 0.2, 48)[None, None, None, :]
    return (base + ramp + 0.05 * torch.rand(6, 3, 32, 48, generator=g)).clamp(0, 1)


def test_tables_hold_mapbench_parameters():
    assert CORRUPTIONS == (
        "camera_crash",
        "frame_lost",
        "color_quant",
        "motion_blur",
        "brightness",
        "low_light",
        "fog",
        "snow",
    )
    assert SEVERITIES == ("easy", "moderate", "hard")
    assert [PARAMETERS["brightness"][s] for s in SEVERITIES] == [0.2, 0.4, 0.5]
    assert [PARAMETERS["low_light"][s] for s in SEVERITIES] == [
        (0.4, 120.0, 0.018),
        (0.3, 50.0, 0.026),
        (0.2, 30.0, 0.038),
    ]
    assert [PARAMETERS["fog"][s] for s in SEVERITIES] == [(2.0, 2.0), (2.5, 1.5), (3.0, 1.4)]
    assert PARAMETERS["snow"]["hard"] == (0.55, 0.3, 4, 0.9, 12, 8, 0.7)
    assert [PARAMETERS["motion_blur"][s] for s in SEVERITIES] == [(15, 5), (15, 12), (20, 15)]
    assert [PARAMETERS["color_quant"][s] for s in SEVERITIES] == [4, 3, 2]
    assert [PARAMETERS["camera_crash"][s] for s in SEVERITIES] == [2, 4, 5]
    assert [PARAMETERS["frame_lost"][s] for s in SEVERITIES] == [2 / 6, 4 / 6, 5 / 6]


@pytest.mark.parametrize("name", CORRUPTIONS)
def test_every_corruption_is_deterministic_and_in_range(images, name):
    for sev in SEVERITIES:
        out, mask = corrupt(images, name, sev, seed=3, index=7, split="test")
        again, mask2 = corrupt(images, name, sev, seed=3, index=7, split="test")
        assert out.shape == images.shape and out.dtype == images.dtype
        assert torch.equal(out, again) and torch.equal(mask, mask2)
        assert mask.shape == (6,) and mask.dtype == torch.bool
        assert float(out.min()) >= 0.0 and float(out.max()) <= 1.0
        assert (out[~mask] == 0).all()
        if name not in ("camera_crash", "frame_lost"):
            assert mask.all() and (out - images).abs().mean() > 1e-3


@pytest.mark.parametrize("name", ["fog", "snow", "motion_blur", "low_light", "frame_lost"])
def test_random_corruptions_vary_with_index(images, name):
    outs = [corrupt(images, name, "hard", seed=0, index=i)[0] for i in range(4)]
    assert any(not torch.equal(outs[0], o) for o in outs[1:])


def test_input_is_not_modified(images):
    before = images.clone()
    for name in CORRUPTIONS:
        corrupt(images, name, "moderate")
    assert torch.equal(images, before)


def test_camera_crash_fixed_for_the_split(images):
    for sev, k in zip(SEVERITIES, (2, 4, 5)):
        views = camera_crash_views(6, sev, seed=11)
        assert 1 <= len(views) <= k and len(views) == len(set(views))  # draws with replacement
        assert len(camera_crash_views(6, sev, seed=11, protocol="mapbench_table")) == k
        for index in range(5):
            _, mask = corrupt(images, "camera_crash", sev, seed=11, index=index, split="val")
            assert sorted(np.flatnonzero(~mask.numpy()).tolist()) == list(views)
    assert any(
        camera_crash_views(6, "easy", seed=s) != camera_crash_views(6, "easy", seed=11) for s in range(5)
    )
    assert camera_crash_views(3, "hard", seed=0, protocol="mapbench_table") == (0, 1, 2)
    with pytest.raises(ValueError, match="valid protocols"):
        camera_crash_views(6, "easy", protocol="maptr")


def test_frame_lost_rate():
    for sev, p in zip(SEVERITIES, (2 / 6, 4 / 6, 5 / 6)):
        drops = torch.stack([~frame_lost_mask(6, sev, seed=0, index=i) for i in range(400)]).float().mean()
        assert abs(float(drops) - p) < 0.04


def test_brightness_matches_kornia_hsv(images):
    import kornia

    out, _ = corrupt(images, "brightness", "moderate")
    hsv = kornia.color.rgb_to_hsv(images)
    hsv[:, 2] = (hsv[:, 2] + 0.4).clamp(0, 1)
    ref = kornia.color.hsv_to_rgb(hsv)
    torch.testing.assert_close(out, ref, atol=2e-4, rtol=0)


def test_color_quant_levels(images):
    for protocol, levels in (("mapbench_code", (4, 3, 2)), ("mapbench_table", (5, 4, 3))):
        for sev, bits in zip(SEVERITIES, levels):
            out, _ = corrupt(images, "color_quant", sev, protocol=protocol)
            assert len(torch.unique(torch.round(out * 255))) <= 2**bits


def test_low_light_darkens(images):
    means = [float(corrupt(images, "low_light", s)[0].mean()) for s in SEVERITIES]
    assert means[0] > means[1] > means[2] and means[0] < float(images.mean())


def test_motion_blur_blurs_and_native_size_scales(images):
    sharp = images[:, :, :, 1:] - images[:, :, :, :-1]
    blurred, _ = corrupt(images, "motion_blur", "hard")
    d_blur = (blurred[:, :, :, 1:] - blurred[:, :, :, :-1]).abs().mean()
    assert d_blur < sharp.abs().mean()
    mild, _ = corrupt(images, "motion_blur", "hard", native_size=(900, 1600))
    assert (mild - images).abs().mean() < (blurred - images).abs().mean()


def test_native_resolution_equals_scaled_for_pointwise_and_identity_round_trip(images):
    for name in ("brightness", "color_quant"):
        a, _ = corrupt(images, name, "hard", native_size=(96, 144), resolution="native")
        b, _ = corrupt(images, name, "hard", native_size=(96, 144))
        torch.testing.assert_close(a, b)
    # the native view resizes back to the input as the loader resizes, at integer and non-integer ratios
    from safemap_geo.data.corrupt.ops import native_view, resize_bilinear

    x = images[0].permute(1, 2, 0).numpy().copy()
    for native in ((96, 144), (70, 101)):
        np.testing.assert_allclose(resize_bilinear(native_view(x, native), (32, 48)), x, atol=1e-6)
    err = np.abs(resize_bilinear(native_view(x, (48, 72)), (32, 48)) - x).mean()
    assert err < 0.5 * np.abs(resize_bilinear(native_view(x, (48, 72), iterations=0), (32, 48)) - x).mean()


def test_bad_protocol_resolution_and_native_size(images):
    with pytest.raises(ValueError, match="valid protocols"):
        corrupt(images, "fog", "easy", protocol="code")
    with pytest.raises(ValueError, match="valid resolutions"):
        corrupt(images, "fog", "easy", resolution="model")
    with pytest.raises(ValueError, match="at least the image size"):
        corrupt(images, "fog", "easy", native_size=(16, 16))
    with pytest.raises(ValueError, match=r"native_size must be \(H, W\)"):
        corrupt(images, "fog", "easy", native_size=(900,))


def test_batched_input_equals_per_sample(images):
    batch = torch.stack([images, images.flip(-1)])
    out, mask = corrupt(batch, "frame_lost", "moderate", seed=2, index=10)
    for b in range(2):
        o, m = corrupt(batch[b], "frame_lost", "moderate", seed=2, index=10 + b)
        assert torch.equal(out[b], o) and torch.equal(mask[b], m)
    out2, _ = corrupt(batch, "fog", "easy", seed=2, index=[4, 9])
    assert torch.equal(out2[1], corrupt(batch[1], "fog", "easy", seed=2, index=9)[0])
    with pytest.raises(ValueError, match="indices"):
        corrupt(batch, "fog", "easy", index=[1, 2, 3])


def test_bad_names_and_inputs(images):
    with pytest.raises(ValueError, match="valid corruptions are.*camera_crash"):
        corrupt(images, "rain", "easy")
    with pytest.raises(ValueError, match="valid severities are.*moderate"):
        corrupt(images, "fog", "extreme")
    with pytest.raises(ValueError, match="shape"):
        corrupt(images[0], "fog", "easy")
    with pytest.raises(ValueError, match="NaN"):
        corrupt(images * float("nan"), "fog", "easy")
    with pytest.raises(ValueError, match="floating"):
        corrupt((images * 255).to(torch.uint8), "fog", "easy")
    with pytest.raises(ValueError, match="seed"):
        corrupt(images, "fog", "easy", seed=-1)
    with pytest.raises(ValueError, match="split"):
        corrupt(images, "fog", "easy", split="dev")


def test_drop_views_is_pure(images):
    mask = torch.tensor([True, False, True, True, False, True])
    before = images.clone()
    out = drop_views(images, mask)
    assert torch.equal(images, before)
    assert (out[1] == 0).all() and (out[4] == 0).all() and torch.equal(out[0], images[0])
    batch = drop_views(images[None].repeat(2, 1, 1, 1, 1), torch.stack([mask, ~mask]))
    assert (batch[1, 0] == 0).all() and torch.equal(batch[1, 1], images[1])
    with pytest.raises(ValueError, match="view_mask"):
        drop_views(images, mask[:3])
    with pytest.raises(ValueError, match="bool"):
        drop_views(images, mask.int())


def test_random_view_mask():
    for k in range(7):
        m = random_view_mask(6, k, np.random.default_rng(k))
        assert m.dtype == torch.bool and int((~m).sum()) == k
    assert torch.equal(random_view_mask(6, 2, 5), random_view_mask(6, 2, 5))
    g = torch.Generator().manual_seed(0)
    assert int((~random_view_mask(6, 3, g)).sum()) == 3
    masks = {tuple(random_view_mask(6, 1, s).tolist()) for s in range(40)}
    assert len(masks) == 6  # every view gets dropped for some seed
    with pytest.raises(ValueError, match="k must be"):
        random_view_mask(6, 7)
    with pytest.raises(ValueError, match="generator"):
        random_view_mask(6, 1, "seed")
