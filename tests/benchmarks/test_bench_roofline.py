"""benchmarks/bench_roofline.py: the per-stage FLOP counts of a tiny model, the staged step's gradients and
the table (no timing is asserted)."""

from __future__ import annotations

import contextlib
import copy
import importlib.util
import json
import sys
from pathlib import Path

import pytest
import torch

BENCHMARKS = Path(__file__).resolve().parents[2] / "benchmarks"
TINY = dict(batch=2, image=(32, 96), resolution=3.0)


@pytest.fixture()
def roofline(monkeypatch):
    """The script as a module, with bench_model importable beside it (as when run as a script)."""
    monkeypatch.syspath_prepend(str(BENCHMARKS))
    spec = importlib.util.spec_from_file_location("bench_roofline", BENCHMARKS / "bench_roofline.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    yield module
    sys.modules.pop("bench_model", None)


@pytest.fixture()
def setup(roofline):
    torch.manual_seed(0)
    return roofline.build_training(**TINY, fused=True)


def test_lift_flops_are_its_projection_count_and_sparse_taps(roofline, setup):
    """The lift's forward: the 1x1 projection conv (a Linear over B*N*h*w pixels: 2 * pixels * in * out), the
    coverage product (B, N) @ (N, Z*Hb*Wb) and 2 * nnz * B * mid for the sparse taps, not their dense size."""
    enc = setup.model.bev_encoder
    b, n = setup.images.shape[:2]
    h, w = (s // setup.model.pv_stride for s in TINY["image"])
    conv = enc.project
    pixels = b * n * h * w
    projection = 2 * pixels * conv.in_channels * conv.out_channels
    hb, wb = setup.grid.shape
    coverage = 2 * b * n * enc.num_heights * hb * wb
    sparse = roofline.lift_sparse_flops(setup)
    assert sparse["nnz"] > 0 and sparse["actual"] == 2 * sparse["nnz"] * b * enc.mid_channels
    assert sparse["dense_equivalent"] > sparse["actual"]
    counted = roofline.count_flops(setup)
    assert counted["lift", "fwd"] == projection + coverage + sparse["dense_equivalent"]
    flops = roofline.corrected_flops(counted, sparse)
    assert flops["lift", "fwd"] == projection + coverage + sparse["actual"]
    # the backward: the sparse transpose product and the projection's weight and input gradients
    assert flops["lift", "bwd"] == 2 * projection + sparse["actual"]
    assert {k: v for k, v in flops.items() if k[0] != "lift"} == {
        k: v for k, v in counted.items() if k[0] != "lift"
    }
    assert set(counted) == {(s, p) for s in roofline.STAGES[:-1] for p in roofline.PHASES} | {
        ("optimiser", "step")
    }


def test_staged_counts_add_up_to_one_counter_over_the_whole_step(roofline, setup):
    whole_setup = copy.deepcopy(setup)
    counted = roofline.count_flops(setup)
    with roofline.FlopCounterMode(display=False) as whole:
        roofline.train_step(whole_setup)
    assert sum(counted.values()) == whole.get_total_flops() > 0
    for stage in ("backbone+neck", "BEV encoder", "decoder"):
        assert counted[stage, "bwd"] > counted[stage, "fwd"] > 0


def test_staged_step_gives_the_gradients_of_one_backward(roofline, setup):
    plain = copy.deepcopy(setup)
    loss_staged = roofline.staged_step(setup, lambda stage, phase: contextlib.nullcontext())
    loss_plain = roofline.train_step(plain)
    assert loss_staged == pytest.approx(loss_plain, rel=1e-6)
    grads = [(p.grad, q.grad) for p, q in zip(setup.model.parameters(), plain.model.parameters())]
    assert all(g is not None for pair in grads for g in pair)
    for g, h in grads:
        torch.testing.assert_close(g, h, rtol=1e-4, atol=1e-6)


def test_rows_fractions_marks_and_table(roofline):
    stages = roofline.STAGES
    flops = {(s, p): 0 for s in stages[:-1] for p in ("fwd", "bwd")}
    flops |= {("backbone+neck", "fwd"): 4e9, ("backbone+neck", "bwd"): 8e9, ("decoder", "fwd"): 1e9}
    flops |= {("decoder", "bwd"): 2e9, ("optimiser", "step"): 0}
    seconds = {k: 0.01 for k in flops}
    seconds |= {("backbone+neck", "bwd"): 0.2, ("decoder", "bwd"): 0.29}
    rows = roofline.roofline_rows(flops, seconds, peak_gflops=100.0)
    assert [r["stage"] for r in rows] == [*stages, "total"]
    by = {r["stage"]: r for r in rows}
    assert by["backbone+neck"]["gflop"] == pytest.approx(12.0)
    assert by["backbone+neck"]["ms"] == pytest.approx(210.0)
    assert by["backbone+neck"]["fraction"] == pytest.approx(12.0 / 0.21 / 100.0)
    assert by["decoder"]["fraction"] == pytest.approx(3.0 / 0.3 / 100.0)
    assert by["lift"]["gflop"] == 0 and by["lift"]["fraction"] is None
    assert by["optimiser"]["ms_fwd"] is None and by["optimiser"]["ms"] == pytest.approx(10.0)
    total = by["total"]
    assert total["gflop"] == pytest.approx(15.0)
    assert total["ms"] == pytest.approx(sum(seconds.values()) * 1e3)
    mark = roofline.marks(rows)
    assert mark == {"furthest": "decoder", "slowest": "decoder"}
    seconds["backbone+neck", "bwd"] = 2.0
    mark = roofline.marks(roofline.roofline_rows(flops, seconds, 100.0))
    assert mark == {"furthest": "backbone+neck", "slowest": "backbone+neck"}
    table = roofline.format_table(rows, {"furthest": "decoder", "slowest": "lift"}).splitlines()
    assert table[0].split()[:2] == ["stage", "GFLOP"]
    lines = {line.split()[0]: line for line in table if line and line[0].isalpha()}
    assert lines["decoder"].endswith("furthest") and lines["lift"].endswith("slowest")
    assert "optimiser" in lines and "total" in lines and "BEV" in lines
    with pytest.raises(ValueError, match="peak_gflops"):
        roofline.roofline_rows(flops, seconds, 0.0)


def test_gemm_rate_checks_and_reports_every_size(roofline):
    rates = roofline.gemm_rate((16, 32), repeats=2)
    assert set(rates) == {16, 32} and all(r > 0 for r in rates.values())
    with pytest.raises(ValueError, match="repeats"):
        roofline.gemm_rate((16,), repeats=0)


@pytest.mark.slow
def test_main_writes_the_table_as_json(roofline, tmp_path, capsys):
    out = tmp_path / "roofline.json"
    argv = ["--quick", "--batch", "1", "--image", "32", "96", "--resolution", "3.0", "--steps", "1"]
    assert roofline.main([*argv, "--threads", "1", "--out", str(out)]) == 0
    result = json.loads(out.read_text())
    assert [r["stage"] for r in result["rows"]] == [*roofline.STAGES, "total"]
    assert result["gemm_peak_gflops"] == max(result["gemm_gflops"].values()) > 0
    assert result["furthest"] in roofline.STAGES and result["slowest"] in roofline.STAGES
    assert result["staged_counted_gflop"] == pytest.approx(result["unstaged_counted_gflop"])
    printed = capsys.readouterr().out
    assert "GEMM limit" in printed and "furthest from the GEMM rate" in printed
