"""The divider clean-up steps on hand-made lines with answers worked out by hand."""

from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import LineString

from safemap_geo.data.map_cleanup import (
    clean_dividers,
    connect_lines,
    lines_overlap,
    remove_lines_on,
    remove_repeated_lines,
)


def _line(*pts) -> LineString:
    return LineString(pts)


def test_overlap_rule():
    a = _line((0, 0), (10, 0))
    assert lines_overlap(a, _line((10, 0), (0, 0)))  # the same line, reversed: ~6 m^2 > 2
    assert lines_overlap(a, _line((0, 0.3), (10, 0.3)))  # 0.3 m apart: a 0.3 m wide overlap, ~3 m^2
    assert not lines_overlap(a, _line((0, 0.5), (10, 0.5)))  # 0.5 m apart: 0.1 m wide, ~1 m^2 < 2
    assert not lines_overlap(a, _line((5, -5), (5, 5)))  # crossing: ~0.36 m^2 < 0.2 * 10
    assert lines_overlap(_line((5, -0.5), (5, 0.5)), a)  # ... unless the shorter is under ~1.8 m


def test_remove_repeated_keeps_the_first_copy():
    a, b, c = _line((0, 0), (10, 0)), _line((10, 0.05), (0, 0.05)), _line((0, 3), (10, 3))
    assert remove_repeated_lines([a, b, c]) == [a, c]
    assert remove_repeated_lines([b, a, c]) == [b, c]


def test_remove_lines_on_boundaries():
    dividers = [_line((0, 0), (10, 0)), _line((0, 4.9), (10, 4.9)), _line((0, 3.5), (10, 3.5))]
    kept = remove_lines_on(dividers, [_line((10, 5), (0, 5))])
    assert kept == [dividers[0], dividers[2]]


@pytest.mark.parametrize(
    "b, expected",
    [
        ([(0, 0), (-5, 0)], [(-5, 0), (0, 0), (5, 0)]),  # start meets start: b reversed, then a
        ([(-5, 0), (0, 0)], [(-5, 0), (0, 0), (5, 0)]),  # start meets end: b then a
        ([(5, 0), (9, 1)], [(0, 0), (5, 0), (9, 1)]),  # end meets start: a then b
        ([(9, 1), (5, 0)], [(0, 0), (5, 0), (9, 1)]),  # end meets end: a then b reversed
        ([(5.05, 0), (9, 1)], [(0, 0), (5, 0), (5.05, 0), (9, 1)]),  # within 0.1 m: the gap bridged
    ],
)
def test_connect_each_end_pairing(b, expected):
    (out,) = connect_lines([_line((0, 0), (5, 0)), LineString(b)])
    np.testing.assert_allclose(np.asarray(out.coords), expected)


def test_connect_chains_and_leaves_apart_lines():
    pieces = [
        _line((10, 0), (20, 0)),
        _line((30, 0), (40, 0)),
        _line((0, 0), (10, 0)),
        _line((20, 0), (30, 0)),
    ]
    far = _line((0, 5), (10, 5))
    out = connect_lines([*pieces, far])
    assert len(out) == 2 and out[1].equals(far)
    np.testing.assert_allclose(np.asarray(out[0].coords), [(0, 0), (10, 0), (20, 0), (30, 0), (40, 0)])
    assert len(connect_lines([_line((0, 0), (5, 0)), _line((5.2, 0), (9, 0))])) == 2  # 0.2 m: apart
    with pytest.raises(ValueError, match="tolerance"):
        connect_lines(pieces, tolerance=0.0)


def test_clean_dividers_in_order():
    shared = [_line((0, 0), (10, 0)), _line((10, 0), (0, 0))]  # one line stored by both of its lanes
    on_edge = _line((0, 5), (10, 5))
    pieces = [_line((10, 0), (20, 0)), _line((20, 0), (10, 0))]
    out = clean_dividers([*shared, on_edge, *pieces], [_line((20, 5), (0, 5))])
    assert len(out) == 1
    np.testing.assert_allclose(np.asarray(out[0].coords), [(0, 0), (10, 0), (20, 0)])
