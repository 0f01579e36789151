"""The evaluation package's structure: modules of one concern each, public names only across modules, and
the public names importable from the modules that have always offered them."""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

import safemap_geo.eval as ev

EVAL_DIR = Path(ev.__file__).parent
MODULES = sorted(p for p in EVAL_DIR.glob("*.py"))
MAX_LINES = 500


@pytest.mark.parametrize("path", MODULES, ids=lambda p: p.name)
def test_module_is_under_the_size_limit(path):
    lines = len(path.read_text().splitlines())
    assert lines <= MAX_LINES, f"{path.name}: {lines} lines (limit {MAX_LINES}); split it by concern"


@pytest.mark.parametrize("path", MODULES, ids=lambda p: p.name)
def test_module_imports_no_private_name_of_the_project(path):
    tree = ast.parse(path.read_text())
    private = [
        f"line {node.lineno}: {alias.name} from {'.' * node.level}{node.module or ''}"
        for node in ast.walk(tree)
        if isinstance(node, ast.ImportFrom)
        and (node.level > 0 or (node.module or "").startswith("safemap_geo"))
        for alias in node.names
        if alias.name.startswith("_") and alias.name != "__future__"
    ]
    assert not private, f"{path.name} imports private names: {private}"


@pytest.mark.parametrize(
    ("module", "names"),
    [
        (
            "safemap_geo.eval.chamfer_ap",
            [
                "DEFAULT_THRESHOLDS",
                "NUM_POINTS",
                "BUFFER_WIDTH",
                "UNMATCHED_SCORE",
                "average_precision",
                "decode_predictions",
                "evaluate",
                "resample_polylines",
                "score_matrix",
            ],
        ),
        (
            "safemap_geo.eval.report",
            [
                "BASELINE",
                "SEVERITIES",
                "Condition",
                "format_metrics",
                "gather_reports",
                "load_report",
                "parse_condition",
                "plot_corruptions",
                "plot_missing_views",
                "plot_random_k",
                "provenance",
                "rows_to_csv",
                "rows_to_markdown",
                "summarize",
                "summary_to_markdown",
                "validate_rows",
                "write_json_atomic",
                "write_report",
            ],
        ),
        ("safemap_geo.eval", list(ev.__all__)),
    ],
)
def test_public_names_stay_importable(module, names):
    mod = importlib.import_module(module)
    missing = [n for n in names if not hasattr(mod, n)]
    assert not missing, f"{module} lost {missing}"
    assert set(names) <= set(mod.__all__)


def test_chunk_sizes_are_named_module_constants():
    from safemap_geo.eval import chamfer_ap, gating, resample

    assert gating.CHUNK_PAIRS > 0 and gating.BOX_CHUNK_PAIRS > 0 and chamfer_ap.CHUNK_SAMPLES > 0
    assert resample.BLOCK_ELEMENTS > 0
