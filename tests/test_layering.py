"""The package's layering, read from the source: each layer imports only the layers below it, and every
atomic file write goes through the one writer in ``utils.io``."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import safemap_geo

ROOT = Path(safemap_geo.__file__).parent

#: layer -> the other layers of safemap_geo it may import
ALLOWED = {
    "geometry": set(),
    "utils": set(),
    "eval": {"utils"},
    "viz": {"geometry"},
    "data": {"geometry", "utils"},
    "models": {"geometry", "utils"},
    "deploy": {"models", "geometry", "utils"},
    "lit": {"data", "eval", "geometry", "models", "utils", "viz"},
    "cli": {"data", "deploy", "eval", "geometry", "lit", "models", "utils", "viz"},
}


def _imports(path: Path, layer: str) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            names = [f"safemap_geo.{layer}"] if node.level == 1 else [node.module or ""]
            if node.level > 1:
                raise AssertionError(
                    f"{path}: relative import above its package ({'.' * node.level}{node.module})"
                )
        else:
            continue
        out |= {n.split(".")[1] for n in names if n.startswith("safemap_geo.")}
    return out - {layer}


def _modules():
    return sorted(p for p in ROOT.rglob("*.py") if len(p.relative_to(ROOT).parts) > 1)


def test_every_layer_is_listed():
    assert {p.relative_to(ROOT).parts[0] for p in _modules()} == set(ALLOWED)


@pytest.mark.parametrize("layer", sorted(ALLOWED))
def test_layer_imports_only_the_layers_below(layer):
    bad = {
        str(p.relative_to(ROOT)): sorted(_imports(p, layer) - ALLOWED[layer])
        for p in _modules()
        if p.relative_to(ROOT).parts[0] == layer
    }
    assert not {k: v for k, v in bad.items() if v}, f"{layer} may import only {sorted(ALLOWED[layer])}"


def test_one_atomic_writer():
    """No module but utils/io.py creates temporary files or renames over a destination itself."""
    offenders = []
    for p in ROOT.rglob("*.py"):
        if p == ROOT / "utils" / "io.py":
            continue
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.Attribute) and node.attr in (
                "replace",
                "rename",
                "mkstemp",
                "NamedTemporaryFile",
            ):
                base = node.value
                if isinstance(base, ast.Name) and base.id in ("os", "tempfile"):
                    offenders.append(f"{p.relative_to(ROOT)}:{node.lineno} {base.id}.{node.attr}")
    assert not offenders, offenders
