import numpy as np
import pytest
import torch

from safemap_geo.data.vectors import is_closed, permutation_set, polyline_length, resample_polyline


def test_resample_polyline_even_spacing_and_endpoints():
    pts = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 4.0]])
    out = resample_polyline(pts, 8)
    assert out.shape == (8, 2)
    np.testing.assert_allclose(out[0], pts[0])
    np.testing.assert_allclose(out[-1], pts[-1])
    steps = np.linalg.norm(np.diff(out, axis=0), axis=1)
    # spacing is even along the path (arc length 7 m / 7 steps = 1 m; the corner chord is shorter)
    assert steps.max() <= 1.0 + 1e-9 and polyline_length(out) <= 7.0 + 1e-9
    assert np.isclose(np.median(steps), 1.0)


def test_resample_keeps_rings_closed_and_handles_duplicates():
    ring = np.array([[0, 0], [2, 0], [2, 1], [2, 1], [0, 1], [0, 0]], dtype=float)
    out = resample_polyline(ring, 20)
    assert is_closed(out)
    np.testing.assert_allclose(out[0], out[-1])
    degenerate = resample_polyline(np.ones((3, 2)), 5)
    np.testing.assert_allclose(degenerate, np.ones((5, 2)))


def test_resample_torch_in_torch_out():
    pts = torch.tensor([[0.0, 0.0], [1.0, 1.0]], dtype=torch.float32)
    out = resample_polyline(pts, 5)
    assert isinstance(out, torch.Tensor) and out.dtype == torch.float32 and out.shape == (5, 2)
    np.testing.assert_allclose(out[2].numpy(), [0.5, 0.5], atol=1e-6)


@pytest.mark.parametrize(
    "pts, msg",
    [(np.zeros((3, 3)), "shape"), (np.zeros((1, 2)), "at least 2"), (np.array([[0, 0], [np.nan, 1]]), "NaN")],
)
def test_resample_bad_input(pts, msg):
    with pytest.raises(ValueError, match=msg):
        resample_polyline(pts, 10)


def test_resample_bad_num():
    with pytest.raises(ValueError, match="num"):
        resample_polyline(np.zeros((2, 2)), 1)


def test_is_closed():
    assert is_closed(np.array([[0, 0], [1, 0], [1, 1], [0, 0]], float))
    assert not is_closed(np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float))
    assert not is_closed(np.array([[0, 0], [0, 0]], float))  # two points are never a ring


def test_permutation_set_polyline():
    pts = resample_polyline(np.array([[0.0, 0.0], [5.0, 1.0]]), 20)
    perms = permutation_set(pts)
    assert perms.shape == (2, 20, 2)
    np.testing.assert_allclose(perms[0], pts)
    np.testing.assert_allclose(perms[1], pts[::-1])


def test_permutation_set_ring_every_cyclic_shift_both_directions():
    ring = resample_polyline(np.array([[0, 0], [4, 0], [4, 2], [0, 2], [0, 0]], float), 20)
    perms = permutation_set(ring)
    assert perms.shape == (2 * 19, 20, 2)
    np.testing.assert_allclose(perms[0], ring)
    for p in perms:  # every entry is a closed ring over the same vertex set
        assert is_closed(p)
        assert {tuple(np.round(v, 6)) for v in p[:-1]} == {tuple(np.round(v, 6)) for v in ring[:-1]}
    starts = {tuple(np.round(p[0], 6)) for p in perms[:19]}
    assert len(starts) == 19  # all shifts distinct
    # second half runs the other way round
    d_fwd = np.cross(perms[0][1] - perms[0][0], perms[0][2] - perms[0][1])
    d_bwd = np.cross(perms[19][1] - perms[19][0], perms[19][2] - perms[19][1])
    area_f = 0.5 * np.sum(perms[0][:-1, 0] * perms[0][1:, 1] - perms[0][1:, 0] * perms[0][:-1, 1])
    area_b = 0.5 * np.sum(perms[19][:-1, 0] * perms[19][1:, 1] - perms[19][1:, 0] * perms[19][:-1, 1])
    assert np.sign(area_f) == -np.sign(area_b) and (d_fwd != 0 or d_bwd != 0 or area_f != 0)


def test_permutation_set_forced_open():
    ring = np.array([[0, 0], [1, 0], [1, 1], [0, 0]], float)
    assert permutation_set(ring, closed=False).shape == (2, 4, 2)
