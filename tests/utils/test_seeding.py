import numpy as np
import pytest
import torch

from safemap_geo.utils.seeding import derive_seed, make_generator, seed_all


def test_seed_all_makes_torch_and_numpy_repeatable():
    seed_all(7)
    a = torch.rand(3), np.random.rand(3)
    seed_all(7)
    b = torch.rand(3), np.random.rand(3)
    assert torch.equal(a[0], b[0])
    assert np.array_equal(a[1], b[1])


def test_derive_seed_has_fixed_values():
    # golden values: the derivation must not change between versions (it seeds benchmark conditions and the
    # per-sample view drops, so a change would silently re-draw every evaluation)
    assert derive_seed(0, "random", 1, 0) == 1060555800571429332
    assert derive_seed(1, "a", 2) == 3834832543194190636


def test_derive_seed_is_key_sensitive():
    assert derive_seed(1, "a", 2) != derive_seed(1, 2, "a")
    assert derive_seed(1, "a") != derive_seed(2, "a")
    assert derive_seed(1, "a") != derive_seed(1, "a", 0)
    assert derive_seed(0, "random", 1, 0) != derive_seed(0, "random", 1, 1)
    assert 0 <= derive_seed(123, 4) < 2**63


def test_make_generator_repeatable():
    x = torch.rand(4, generator=make_generator(3, "k"))
    y = torch.rand(4, generator=make_generator(3, "k"))
    z = torch.rand(4, generator=make_generator(3, "other"))
    assert torch.equal(x, y)
    assert not torch.equal(x, z)


@pytest.mark.parametrize("bad", [-1, 1.5, "3", True])
def test_bad_seed_raises(bad):
    with pytest.raises(ValueError, match="seed"):
        derive_seed(bad, 1)
