"""Smoke test of benchmarks/bench_export.py: it exports, runs and reports every ratio (no timing is
asserted)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_export.py"

pytest.importorskip("onnxruntime", reason="the [export] extra")


@pytest.mark.slow
def test_bench_export_reports_ratios(tmp_path):
    spec = importlib.util.spec_from_file_location("bench_export", BENCH)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    out = tmp_path / "bench.json"
    assert (
        bench.main(
            [
                "--image",
                "32",
                "96",
                "--resolution",
                "3.0",
                "--repeats",
                "2",
                "--warmup",
                "1",
                "--json",
                str(out),
            ]
        )
        == 0
    )
    result = json.loads(out.read_text())
    assert set(result["ratios"]) >= {
        "ort_speedup_baseline",
        "safemap_over_baseline_ort",
        "safemap_m1_over_baseline_ort",
    }
    assert all(v > 0 for v in result["ratios"].values()) and set(result["checks"]) == {
        "ort_speedup_baseline",
        "safemap_over_baseline_ort",
        "safemap_m1_over_baseline_ort",
    }
