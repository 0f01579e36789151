"""Tests of safemap_geo.models.targets."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from safemap_geo.geometry import BevGrid
from safemap_geo.models.targets import (
    build_targets,
    is_closed,
    permutation_set,
    rasterize_polylines,
    resample_polyline,
)

GRID = BevGrid(resolution=0.6)  # 100 x 50 cells: the shapes below
SQUARE = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0], [0.0, 0.0]])


def test_resample_polyline_uniform_arc_length_and_ends():
    line = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 1.0]])  # length 4
    out = resample_polyline(line, 5)
    np.testing.assert_allclose(out, [[0, 0], [1, 0], [2, 0], [3, 0], [3, 1]], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(np.diff(out, axis=0), axis=1), 1.0)
    assert np.array_equal(resample_polyline(np.zeros((3, 2)), 4), np.zeros((4, 2)))


@pytest.mark.parametrize("bad", [np.zeros((1, 2)), np.zeros((3, 3)), np.array([[0.0, 0.0], [np.nan, 1.0]])])
def test_resample_polyline_rejects_bad_input(bad):
    with pytest.raises(ValueError, match="polyline"):
        resample_polyline(bad, 10)


def test_permutation_set_polyline_two_directions():
    pts = resample_polyline(np.array([[0.0, 0.0], [10.0, 0.0]]), 20)
    perms = permutation_set(pts)
    assert perms.shape == (2, 20, 2) and not is_closed(pts)
    assert np.array_equal(perms[0], pts) and np.array_equal(perms[1], pts[::-1])


def test_permutation_set_closed_ring_38_distinct_closed_orderings():
    pts = resample_polyline(SQUARE, 20)
    assert is_closed(pts)
    perms = permutation_set(pts)
    assert perms.shape == (38, 20, 2)
    assert np.array_equal(perms[0], pts)
    assert np.allclose(perms[:, 0], perms[:, -1])  # every ordering re-closed
    assert len({p.round(9).tobytes() for p in perms}) == 38
    # every ordering visits the same 19 distinct points
    ref = np.sort(pts[:-1].round(9).view(complex).ravel())
    for p in perms:
        assert np.array_equal(np.sort(p[:-1].round(9).view(complex).ravel()), ref)


def test_build_targets_shapes_padding_and_normalisation():
    line = np.array([[30.0, 15.0], [-30.0, -15.0]])
    targets = build_targets(
        [[line, SQUARE], [line]], [torch.tensor([0, 1]), torch.tensor([2])], GRID, num_pts=20
    )
    t0, t1 = targets
    assert t0["labels"].tolist() == [0, 1] and t0["labels"].dtype == torch.long
    assert t0["points"].shape == (2, 20, 2) and t0["perms"].shape == (2, 38, 20, 2)
    assert t0["perm_valid"].shape == (2, 38) and t0["perm_valid"].dtype == torch.bool
    assert t0["perm_valid"].sum(1).tolist() == [2, 38]
    assert t1["perms"].shape == (1, 2, 20, 2) and t1["perm_valid"].all()
    # normalised: the line runs from the front-left corner (1, 1) to the back-right corner (0, 0)
    np.testing.assert_allclose(t0["points"][0, 0].numpy(), [1.0, 1.0], atol=1e-6)
    np.testing.assert_allclose(t0["points"][0, -1].numpy(), [0.0, 0.0], atol=1e-6)
    assert torch.equal(t0["perms"][:, 0], t0["points"])
    assert t0["seg"].shape == (3, *GRID.shape) and t0["seg"][0].sum() > 0 and t0["seg"][2].sum() == 0


def test_build_targets_empty_sample():
    (t,) = build_targets([[]], [torch.zeros(0, dtype=torch.long)], GRID, num_pts=10)
    assert t["labels"].shape == (0,) and t["points"].shape == (0, 10, 2)
    assert t["perms"].shape == (0, 2, 10, 2) and t["perm_valid"].shape == (0, 2)


@pytest.mark.parametrize(
    "gt_pts, gt_labels, match",
    [
        ([[np.zeros((2, 2))]], [torch.tensor([0, 1])], "1 polylines but 2 labels"),
        ([[np.zeros((2, 2))]], [torch.tensor([3])], "labels outside"),
        ([[np.zeros((2, 2))], []], [torch.tensor([0])], "2 samples of gt_pts but 1"),
    ],
)
def test_build_targets_rejects_inconsistent_input(gt_pts, gt_labels, match):
    with pytest.raises(ValueError, match=match):
        build_targets(gt_pts, gt_labels, GRID)


def test_rasterize_polylines_orientation():
    # a line along ego x at y = +14.7 (near the left edge) lands in the leftmost column, all rows
    mask = rasterize_polylines([np.array([[-29.7, 14.7], [29.7, 14.7]])], [2], GRID)
    assert mask.shape == (3, 100, 50) and mask.dtype == np.float32
    cols = np.nonzero(mask[2].any(0))[0]
    assert cols.tolist() == [0] and mask[2, :, 0].sum() == 100
    # a short stub just ahead of the ego car in the front half: row < 50
    mask = rasterize_polylines([np.array([[10.0, 0.0], [11.0, 0.0]])], [0], GRID)
    rows, _ = np.nonzero(mask[0])
    assert rows.max() < 50 and rows.min() >= 31
