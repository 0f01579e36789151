"""Smoke test of benchmarks/bench_safemap.py: it runs and reports every number (no timing is asserted)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

BENCH = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_safemap.py"


def test_bench_safemap_reports_ratios_and_parameters(tmp_path):
    spec = importlib.util.spec_from_file_location("bench_safemap", BENCH)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    out = tmp_path / "bench.json"
    rc = bench.main(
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
            "--threads",
            "1",
            "--json",
            str(out),
        ]
    )
    assert rc == 0
    result = json.loads(out.read_text())
    for key in ("ratio", "ratio_paired", "ratio_of_min"):
        assert set(result[key]) == {"full", "missing"} and all(v > 0 for v in result[key].values())
    assert result["gpvr_ms"] > 0
    assert result["params"]["overhead"] == result["params"]["safemap"] - result["params"]["baseline"] > 0
