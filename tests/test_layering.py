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
    "viz": {"geometry", "utils"},
    "data": {"geometry", "utils"},
    "models": {"geometry", "utils"},
    "deploy": {"models", "geometry", "utils"},
    "lit": {"data", "eval", "geometry", "models", "utils", "viz"},
    "study": {"eval", "lit", "utils"},
    "cli": {"data", "deploy", "eval", "geometry", "lit", "models", "study", "utils", "viz"},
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


#: data/ by source: the shared core imports no source; the real-data modules never import SynthRoad, but the
#: exporters (``export*``), which write SynthRoad in a real format
DATA_ALLOWED = {
    "core": set(),
    "corrupt": {"core"},
    "synthroad": {"core"},
    "real": {"core", "synthroad", "real"},
}


def _data_room(module: str) -> str:
    parts = module.split(".")
    return parts[2] if len(parts) > 3 and parts[2] in DATA_ALLOWED else "core"


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _project_imports(path: Path, modules: set[str]) -> set[str]:
    """Every safemap_geo module ``path`` imports, at module level or inside a function (``from pkg import
    mod`` counts as importing ``pkg.mod``, not the package)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            for a in node.names:
                sub = f"{node.module}.{a.name}"
                out.add(sub if sub in modules else node.module)
    return {n for n in out if n in modules}


def _graph() -> dict[str, set[str]]:
    paths = {_module_name(p): p for p in ROOT.rglob("*.py")}
    return {m: _project_imports(p, set(paths)) - {m} for m, p in paths.items()}


def test_data_rooms_import_downwards():
    bad = []
    for m, deps in _graph().items():
        if not m.startswith("safemap_geo.data."):
            continue
        room = _data_room(m)
        for n in deps:
            if n.startswith("safemap_geo.data.") and _data_room(n) not in DATA_ALLOWED[room] | {room}:
                bad.append(f"{m} -> {n}")
            reader = not m.rsplit(".", 1)[-1].startswith("export")
            if room == "real" and reader and _data_room(n) == "synthroad":
                bad.append(f"{m} -> {n} (a real-data reader importing SynthRoad)")
    assert not bad, bad


def test_no_import_circle():
    """No module reaches itself through the package's imports (function-level imports included)."""
    graph = _graph()
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    circles = []

    def visit(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                group.append(w)
                if w == v:
                    break
            if len(group) > 1:
                circles.append(sorted(group))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    assert not circles, circles


MAX_MODULE_LINES = 400
MAX_FUNCTION_LINES = 80


def _too_long(path: Path) -> list[str]:
    text = path.read_text()
    out = [f"{path.name}: {text.count(chr(10))} lines"] if text.count("\n") > MAX_MODULE_LINES else []
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            n = node.end_lineno - node.lineno + 1
            if n > MAX_FUNCTION_LINES:
                out.append(f"{path.name}:{node.lineno} {node.name}: {n} lines")
    return out


def test_modules_and_functions_stay_small():
    """No module of the package or the benchmarks over 400 lines, no function over 80."""
    files = [*ROOT.rglob("*.py"), *(ROOT.parents[1] / "benchmarks").glob("*.py")]
    long = [line for p in sorted(files) for line in _too_long(p)]
    assert not long, long


def test_the_size_check_can_fail(tmp_path):
    body = "\n".join(f"    x{i} = {i}" for i in range(MAX_FUNCTION_LINES))
    path = tmp_path / "long.py"
    path.write_text(f"def f():\n{body}\n")
    assert _too_long(path) == [f"long.py:1 f: {MAX_FUNCTION_LINES + 1} lines"]
