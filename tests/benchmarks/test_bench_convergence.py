"""Tests of benchmarks/bench_convergence.py's reading and summarising (the training runs are the CLI's)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_convergence.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_convergence", BENCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_recipes_are_the_supervision_group_none_first(bench):
    names = bench.recipes_available()
    assert names[0] == "none" and "one_to_many" in names
    assert sorted(names) == sorted(p.stem for p in (BENCH.parents[1] / "conf" / "supervision").glob("*.yaml"))


def test_read_curve_merges_resumed_versions_and_counts_steps_taken(bench, tmp_path):
    for version, rows in ((0, "9,,0.1\n19,0.5,\n"), (1, "19,,0.2\n29,,0.3\n")):
        d = tmp_path / "csv" / f"version_{version}"
        d.mkdir(parents=True)
        (d / "metrics.csv").write_text("step,train/loss,val/mAP\n" + rows)
    assert bench.read_curve(tmp_path) == [(10, 0.1), (20, 0.2), (30, 0.3)]


def test_steps_to_and_table(bench):
    curve = [(50, 0.1), (100, 0.26), (150, 0.24)]
    assert bench.steps_to(curve, 0.25) == 100 and bench.steps_to(curve, 0.3) is None
    records = {
        "none": {"curve": curve, "steps_to_target": None, "steps": 150},
        "x": {"curve": [(150, 0.4)], "steps_to_target": 150, "steps": 150},
    }
    text = bench.table(
        records, {"none": {"cpu_s_per_step": 1.0}, "x": {"cpu_s_per_step": 1.3}}, "none", "none"
    )
    rows = text.splitlines()
    assert (
        rows[2] == "| none | not by 150 | 24.0 % at 150 | 1.00 | 1.00x | 24.0 % at 150 | (reference) | on |"
    )
    # x's curve has no point at 150 / 1.3 = 115 steps: no equal-CPU reading
    assert rows[3] == "| x | 150 | 40.0 % at 150 | 1.30 | 1.30x | - | - | off |"
    records["y"] = {"curve": [(50, 0.2), (100, 0.3), (150, 0.5)], "steps_to_target": 100, "steps": 150}
    records["z"] = {"curve": [(50, 0.1), (100, 0.2), (150, 0.22)], "steps_to_target": None, "steps": 150}
    costs = {"none": {"cpu_s_per_step": 1.0}, "y": {"cpu_s_per_step": 1.5}, "z": {"cpu_s_per_step": 1.2}}
    rows = bench.table(records, costs, "none", "none").splitlines()
    assert rows[4].endswith("| 30.0 % at 100 | yes | off |")  # 150 * 1.0 / 1.5 = 100 steps: 30 % > 24 %
    assert rows[5].endswith("| 21.0 % at 125 | no | off |")  # 125 steps: halfway from 20 % to 22 %


def test_map_at_interpolates_inside_the_curve(bench):
    curve = [(50, 0.1), (100, 0.3)]
    assert bench.map_at(curve, 75) == pytest.approx(0.2)
    assert bench.map_at(curve, 100) == pytest.approx(0.3)
    assert bench.map_at(curve, 40) is None and bench.map_at(curve, 101) is None


def test_default_recipe_is_train_yamls(bench):
    assert bench.default_recipe() in bench.recipes_available()


def test_unknown_recipe_is_one_line(bench, capsys):
    assert bench.main(["--recipes", "nope", "--out", "/nonexistent"]) == 2
    assert "unknown recipes ['nope']" in capsys.readouterr().err


def test_partial_runs_are_marked(bench, tmp_path):
    import argparse

    d = tmp_path / "runs" / "pv_seg" / "csv" / "version_0"
    d.mkdir(parents=True)
    (d / "metrics.csv").write_text("step,val/mAP\n49,0.01\n99,0.03\n")
    args = argparse.Namespace(out=tmp_path, steps=1000, eval_every=50, extra=[])
    rec = bench.partial_record("pv_seg", args)
    assert rec["partial"] and rec["curve"] == [(50, 0.01), (100, 0.03)]
    assert bench.partial_record("depth", args) is None
    row = bench.table({"pv_seg": rec}, {}, "none").splitlines()[2]
    assert row == "| pv_seg (partial, to step 100) | not by 100 | 3.0 % at 100 | - | - | - | - | off |"


def test_sigterm_reaches_the_training_and_the_benchmark_exits_143(tmp_path):
    """Stopping the benchmark stops the training it runs (which writes last.ckpt there), not only itself."""
    import signal
    import subprocess
    import sys
    import time

    child = (
        "import pathlib, signal, sys, time\n"
        f"d = pathlib.Path({str(tmp_path)!r})\n"
        "def stop(*_):\n"
        "    (d / 'child_stopped').touch(); sys.exit(143)\n"
        "signal.signal(signal.SIGTERM, stop)\n"
        "(d / 'child_started').touch()\n"
        "time.sleep(60)\n"
    )
    driver = (
        "import importlib.util, sys\n"
        f"spec = importlib.util.spec_from_file_location('b', {str(BENCH)!r})\n"
        "b = importlib.util.module_from_spec(spec); spec.loader.exec_module(b)\n"
        f"b.train_command = lambda *a, **k: [sys.executable, '-c', {child!r}]\n"
        f"sys.exit(b.main(['--recipes', 'none', '--out', {str(tmp_path / 'out')!r}, '--cost-steps', '0']))\n"
    )
    bench_proc = subprocess.Popen([sys.executable, "-c", driver], stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not (tmp_path / "child_started").exists():
        assert bench_proc.poll() is None and time.monotonic() < deadline, bench_proc.stderr.read()
        time.sleep(0.05)
    bench_proc.send_signal(signal.SIGTERM)
    _, err = bench_proc.communicate(timeout=30)
    assert bench_proc.returncode == 143, err
    assert (tmp_path / "child_stopped").exists()
    assert "stopped by SIGTERM; run the same command to resume" in err and "Traceback" not in err
