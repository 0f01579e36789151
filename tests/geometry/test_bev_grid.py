"""Tests of safemap_geo.geometry.bev_grid (BevGrid)."""

from __future__ import annotations

import dataclasses

import pytest
import torch
import torch.nn.functional as F

from safemap_geo.geometry import BevGrid


def test_default_layout():
    grid = BevGrid()
    assert grid.shape == (50, 25) and grid.cell_size == pytest.approx((1.2, 1.2))
    c = grid.cell_centres(dtype=torch.float64)
    assert c.shape == (50, 25, 2)
    # row 0 is the front edge (x = +30), column 0 the left edge (y = +15)
    assert torch.allclose(c[0, 0], torch.tensor([29.4, 14.4], dtype=torch.float64))
    assert torch.allclose(c[-1, -1], torch.tensor([-29.4, -14.4], dtype=torch.float64))
    assert (c[1:, :, 0] < c[:-1, :, 0]).all() and (c[:, 1:, 1] < c[:, :-1, 1]).all()


def test_hashable_frozen_equal():
    a, b = BevGrid(), BevGrid((-30, 30), (-15, 15), 1.2)
    assert a == b and hash(a) == hash(b) and len({a, b, BevGrid(resolution=0.6)}) == 2
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.resolution = 1.0  # type: ignore[misc]


def test_round_trips():
    grid = BevGrid((-20, 40), (-10, 14), 0.5)
    g = torch.Generator().manual_seed(0)
    xy = torch.rand(100, 2, generator=g, dtype=torch.float64) * torch.tensor([60.0, 24.0]) + torch.tensor(
        [-20.0, -10.0]
    )
    assert torch.allclose(grid.normalized_to_metric(grid.metric_to_normalized(xy)), xy)
    assert torch.allclose(grid.cell_to_metric(grid.metric_to_cell(xy)), xy)
    n = grid.metric_to_normalized(xy)
    assert ((n >= 0) & (n <= 1)).all()
    assert torch.allclose(grid.grid_sample_to_normalized(grid.normalized_to_grid_sample(n)), n)
    corners = grid.metric_to_normalized(torch.tensor([[-20.0, -10.0], [40.0, 14.0]]))
    assert torch.allclose(corners, torch.tensor([[0.0, 0.0], [1.0, 1.0]]))
    assert grid.metric_to_cell(torch.tensor([[39.75, 13.75]])).tolist() == [[0.0, 0.0]]


def test_grid_sample_reads_the_right_cell():
    grid = BevGrid((-3, 3), (-2, 2), 1.0)  # 6 x 4
    hb, wb = grid.shape
    raster = torch.arange(hb * wb, dtype=torch.float64).reshape(1, 1, hb, wb)
    centres = grid.cell_centres(dtype=torch.float64)
    gs = grid.metric_to_grid_sample(centres)[None]
    out = F.grid_sample(raster, gs, align_corners=False)
    assert torch.allclose(out, raster, atol=1e-9)


def test_non_dividing_resolution():
    grid = BevGrid((0, 10), (0, 5), 0.3)  # 33.3 -> 33, 16.7 -> 17
    assert grid.shape == (33, 17)
    assert grid.cell_size == pytest.approx((10 / 33, 5 / 17))
    c = grid.cell_centres(dtype=torch.float64)
    assert float(c[0, 0, 0]) == pytest.approx(10 - 5 / 33) and float(c[-1, -1, 1]) == pytest.approx(2.5 / 17)


def test_contains():
    grid = BevGrid()
    assert grid.contains(torch.tensor([[0.0, 0.0], [30.0, -15.0], [31.0, 0.0], [0.0, -15.1]])).tolist() == [
        True,
        True,
        False,
        False,
    ]


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"x_range": (10, -10)}, "x_range must have min < max"),
        ({"y_range": (5, 5)}, "y_range must have min < max"),
        ({"x_range": (0, float("inf"))}, "x_range must be finite"),
        ({"y_range": (1, 2, 3)}, r"y_range must be a pair"),
        ({"resolution": 0.0}, "resolution must be positive"),
        ({"resolution": -1.0}, "resolution must be positive"),
        ({"resolution": 100.0}, "resolution 100.0 is larger than the window"),
    ],
)
def test_validation(kwargs, message):
    with pytest.raises(ValueError, match=message):
        BevGrid(**kwargs)


def test_bad_coordinate_shape():
    with pytest.raises(ValueError, match=r"xy must have shape \(\.\.\., 2\)"):
        BevGrid().metric_to_normalized(torch.zeros(3, 3))
