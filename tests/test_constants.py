"""Each shared constant has one definition in the package: no other module spells its value out."""

from __future__ import annotations

import ast
import functools
from pathlib import Path

import pytest

from safemap_geo.geometry.bev_grid import WINDOW
from safemap_geo.geometry.rig import RIG_PRESETS
from safemap_geo.utils.conventions import CLASSES, SEVERITIES

ROOT = Path(__file__).resolve().parents[1] / "src" / "safemap_geo"

HOMES = {
    "CLASSES": (CLASSES, "utils/conventions.py"),
    "SEVERITIES": (SEVERITIES, "utils/conventions.py"),
    "RIG_PRESETS": (RIG_PRESETS, "geometry/rig.py"),
    "WINDOW": (WINDOW, "geometry/bev_grid.py"),
}


def _literal(node: ast.AST):
    """The value of a tuple / list literal of constants (nested), as nested tuples; None otherwise."""
    if isinstance(node, ast.Constant) and not isinstance(node.value, bool):
        return node.value
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
        inner = _literal(node.operand)
        return -inner if isinstance(inner, (int, float)) else None
    if isinstance(node, (ast.Tuple, ast.List)):
        items = [_literal(e) for e in node.elts]
        return None if any(i is None for i in items) else tuple(items)
    return None


def _same(a, b) -> bool:
    if isinstance(a, tuple) and isinstance(b, tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return not isinstance(a, tuple) and not isinstance(b, tuple) and a == b


@functools.cache
def _package_literals() -> tuple[tuple[str, object], ...]:
    """``(place, value)`` of every tuple / list literal of constants in the package."""
    out = []
    for path in sorted(ROOT.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            lit = _literal(node) if isinstance(node, (ast.Tuple, ast.List)) else None
            if lit is not None:
                out.append((f"{path.relative_to(ROOT)}:{node.lineno}", lit))
    return tuple(out)


def _spelled_out(value) -> list[str]:
    """Every place in the package where ``value`` is written as a literal."""
    return [place for place, lit in _package_literals() if _same(lit, value)]


@pytest.mark.parametrize("name", sorted(HOMES))
def test_a_constant_is_spelled_out_once(name):
    value, home = HOMES[name]
    places = _spelled_out(value)
    assert len(places) == 1 and places[0].startswith(home + ":"), f"{name} written out at {places}"


@pytest.mark.parametrize("axis", [0, 1])
def test_the_window_ranges_are_not_spelled_out_elsewhere(axis):
    places = _spelled_out(WINDOW[axis])
    assert all(p.startswith("geometry/bev_grid.py:") for p in places), (
        f"WINDOW[{axis}] written out at {places}"
    )


def test_the_literal_finder_sees_a_copy(tmp_path):
    """The check can fail: a module that writes the class names again is found."""
    tree = ast.parse('NAMES = ("divider", "ped_crossing", "boundary")\nOTHER = ["divider"]')
    found = [_literal(n) for n in ast.walk(tree) if isinstance(n, (ast.Tuple, ast.List))]
    assert sum(_same(f, CLASSES) for f in found) == 1
    assert _same(_literal(ast.parse("((-30.0, 30.0), (-15.0, 15.0))", mode="eval").body), WINDOW)
