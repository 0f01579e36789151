"""Tests of safemap_geo.models.matcher."""

from __future__ import annotations

import numpy as np
import torch

from safemap_geo.geometry import BevGrid
from safemap_geo.models.matcher import HungarianMatcher, focal_class_cost, ordered_points_cost
from safemap_geo.models.targets import build_targets

GRID = BevGrid()
SQUARE = np.array([[0.0, 0.0], [6.0, 0.0], [6.0, 4.0], [0.0, 4.0], [0.0, 0.0]])
LINE = np.array([[-20.0, 5.0], [20.0, 8.0]])


def _targets():
    return build_targets([[LINE, SQUARE]], [torch.tensor([0, 1])], GRID, num_pts=20)


def test_matcher_picks_the_best_permutation_and_query():
    (t,) = _targets()
    q = 6
    points = torch.rand(q, 20, 2, generator=torch.Generator().manual_seed(0))
    # query 4 predicts the line reversed; query 1 predicts the ring from its 8th point, the other way round
    points[4] = t["perms"][0, 1] + 0.002
    reversed_shift = int(torch.nonzero(t["perm_valid"][1]).max()) - 12  # some permutation in the second half
    points[1] = t["perms"][1, reversed_shift] - 0.001
    logits = torch.full((1, q, 3), -3.0)
    ((query_idx, gt_idx, perm_idx),) = HungarianMatcher()(logits, points[None], [t])
    assert gt_idx.tolist() == [0, 1]
    assert query_idx.tolist() == [4, 1]
    assert perm_idx.tolist() == [1, reversed_shift]


def test_matcher_class_cost_breaks_geometric_ties():
    (t,) = _targets()
    points = t["perms"][0, 0].expand(2, 20, 2).clone()  # two queries, both exactly on the line (GT 0)
    points = torch.cat([points, torch.rand(3, 20, 2)])
    logits = torch.full((1, 5, 3), -4.0)
    logits[0, 1, 0] = 3.0  # query 1 is confident about class 0 (divider)
    ((query_idx, gt_idx, _),) = HungarianMatcher()(logits, points[None], [t])
    assert query_idx[gt_idx == 0].item() == 1


def test_matcher_handles_empty_targets_and_fewer_queries_than_gts():
    (t,) = _targets()
    empty = build_targets([[]], [torch.zeros(0, dtype=torch.long)], GRID, num_pts=20)[0]
    logits, points = torch.zeros(2, 1, 3), torch.rand(2, 1, 20, 2)
    out = HungarianMatcher()(logits, points, [t, empty])
    assert [len(o[0]) for o in out] == [1, 0]
    assert all(o[0].dtype == torch.long for o in out)


def test_costs_values():
    logits = torch.tensor([[5.0, -5.0], [-5.0, 5.0]])
    c = focal_class_cost(logits, torch.tensor([0]))
    assert c[0, 0] < 0 < c[1, 0]
    perms = torch.zeros(1, 2, 3, 2)
    perms[0, 1] = 1.0
    valid = torch.tensor([[True, False]])
    cost, best = ordered_points_cost(torch.ones(1, 3, 2), perms, valid)
    assert best.item() == 0 and torch.isclose(cost, torch.tensor([[2.0]])).all()  # invalid perm 1 ignored
    cost, best = ordered_points_cost(torch.ones(1, 3, 2), perms, torch.ones(1, 2, dtype=torch.bool))
    assert best.item() == 1 and cost.item() == 0.0
