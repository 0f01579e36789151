import numpy as np
import pytest

from safemap_geo.data.synthroad.textures import crop, grain_texture, noise_texture


def test_textures_are_cached_deterministic_and_read_only():
    a = noise_texture(64)
    assert a is noise_texture(64)
    assert np.array_equal(a, noise_texture.__wrapped__(64))
    assert a.shape == (64, 64, 3) and a.dtype == np.uint8 and not a.flags.writeable
    assert 110 < a.mean() < 146 and 10 < a.std() < 30
    g = grain_texture(32)
    assert g.shape == (32, 32, 3) and 10 < g.std() < 30


def test_crop_views_and_tiling():
    tex = np.arange(10 * 10 * 3, dtype=np.uint8).reshape(10, 10, 3)
    c = crop(tex, (4, 5), (3, 2))
    assert c.shape == (4, 5, 3) and np.array_equal(c, tex[3:7, 2:7])
    assert np.shares_memory(c, tex)
    big = crop(tex, (25, 12), (0, 0))
    assert big.shape == (25, 12, 3) and np.array_equal(big[10:20, :10], tex)
    wrapped = crop(tex, (4, 5), (7 + 7, 0))  # offsets wrap into range
    assert wrapped.shape == (4, 5, 3)


def test_bad_sizes():
    with pytest.raises(ValueError, match="size"):
        noise_texture(8)
    with pytest.raises(ValueError, match="size"):
        grain_texture(4)
