import pytest
import torch

from safemap_geo.lit.view_masking import ViewMasking, sample_view_mask


def test_sample_view_mask_drops_exactly_k():
    g = torch.Generator().manual_seed(0)
    for k in range(0, 6):
        m = sample_view_mask(6, k, g)
        assert m.dtype == torch.bool and int((~m).sum()) == k


def test_prob_one_drops_k_per_sample_and_is_deterministic():
    vm = ViewMasking(prob=1.0, k=2, seed=3)
    a = vm(6, epoch=0, keys=list(range(16)))
    b = vm(6, epoch=0, keys=list(range(16)))
    assert a.shape == (16, 6)
    assert torch.equal(a, b)
    assert ((~a).sum(1) == 2).all()
    # the draw depends on the sample and the epoch, not on the batch it lands in
    assert torch.equal(vm(6, 0, [5])[0], a[5])
    assert not torch.equal(vm(6, 1, list(range(16))), a)
    # all combinations show up over many samples
    assert len({tuple(r.tolist()) for r in a}) > 4


def test_prob_fraction_and_zero():
    vm = ViewMasking(prob=0.5, k=1, seed=0)
    m = vm(6, 0, list(range(400)))
    frac = float((~m).any(1).float().mean())
    assert 0.4 < frac < 0.6
    assert ViewMasking(prob=0.0)(6, 0, list(range(10))).all()


@pytest.mark.parametrize("kw", [{"prob": 1.5}, {"prob": -0.1}, {"k": 0}, {"k": 1.5}])
def test_bad_config(kw):
    with pytest.raises(ValueError, match="view_masking"):
        ViewMasking(**kw)


def test_k_too_large_for_rig():
    with pytest.raises(ValueError, match="leaves no view"):
        ViewMasking(prob=1.0, k=6)(6, 0, [0])
