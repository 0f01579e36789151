"""safemap-export-onnx end to end: a tiny trained checkpoint to ONNX, checked against eager PyTorch."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("onnxruntime", reason="the [export] extra (make install installs it)")


@pytest.mark.slow
def test_export_a_trained_checkpoint(trained_run, run_cli, tmp_path):
    out = tmp_path / "model.onnx"
    proc = run_cli(
        "safemap_geo.cli.export_onnx",
        f"ckpt_path={trained_run}",
        f"out={out}",
        "exporter=torchscript",
        f"hydra.run.dir={tmp_path / 'log'}",
    )
    assert out.is_file()
    log = proc.stdout + proc.stderr
    assert "onnxruntime vs eager" in log and "2 view(s)" in log
    speed = json.loads(out.with_suffix(".speed.json").read_text())
    assert speed["eager_ms"] > 0 and speed["ort_ms"] > 0 and speed["ort_threads"] == 1
    assert speed["ratio"] == pytest.approx(speed["eager_ms"] / speed["ort_ms"])
    assert f"{speed['ratio']:.2f}x" in log

    from safemap_geo.deploy.onnx import OnnxMapRunner

    runner = OnnxMapRunner(out)
    assert runner.kind == "baseline" and len(runner.cameras) == 6 and runner.image_size == (32, 64)


@pytest.mark.slow
def test_user_errors_are_one_line(run_cli, tmp_path):
    proc = run_cli(
        "safemap_geo.cli.export_onnx",
        f"ckpt_path={tmp_path / 'nope.ckpt'}",
        f"hydra.run.dir={tmp_path / 'log'}",
        check=False,
    )
    assert proc.returncode == 2
    assert (
        proc.stderr.strip().splitlines()[-1].startswith("error: ckpt_path=")
        and "Traceback" not in proc.stderr
    )
