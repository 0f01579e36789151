"""Smoke test of benchmarks/profile_onnx.py: it profiles the exported baseline and compares the session
options (no timing is asserted)."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[2] / "benchmarks"

pytest.importorskip("onnxruntime", reason="the [export] extra")


@pytest.fixture()
def profile(monkeypatch):
    """The script as a module, with bench_export importable beside it (as when run as a script)."""
    monkeypatch.syspath_prepend(str(BENCHMARKS))
    spec = importlib.util.spec_from_file_location("profile_onnx", BENCHMARKS / "profile_onnx.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    yield module
    sys.modules.pop("bench_export", None)


@pytest.mark.slow
def test_profile_reports_stages_operators_and_options(profile, tmp_path):
    out = tmp_path / "profile.json"
    argv = ["--image", "32", "96", "--resolution", "3.0", "--runs", "2", "--rounds", "1", "--json", str(out)]
    assert profile.main(argv) == 0
    result = json.loads(out.read_text())
    total = result["total_ms"]
    assert total > 0 and sum(result["stage"].values()) == pytest.approx(total)
    assert sum(result["op"].values()) == pytest.approx(total) and "Conv" in result["op"]
    assert {"CNN (backbone + neck)", "lifting", "decoder cross-attention"} <= set(result["stage"])
    assert set(result["options"]) == set(profile.VARIANTS)
    assert result["options"]["all_1thread"]["paired_ratio"] == 1.0


def test_stage_names(profile):
    assert profile.stage_of("/backbone/stem/stem.0/Conv") == "CNN (backbone + neck)"
    assert profile.stage_of("/lifter/Gather_3") == "lifting"
    assert profile.stage_of("/decoder/layers.1/self_attn/intra/MatMul") == "decoder self-attention (intra)"
    assert profile.stage_of("/decoder/layers.0/ffn/ffn.0/MatMul") == "decoder FFN"
    assert profile.stage_of("/decoder/cls_heads.2/Gemm") == "decoder heads, queries"
