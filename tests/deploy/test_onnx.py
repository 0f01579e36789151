"""Tests of safemap_geo.deploy.onnx: onnxruntime parity with eager PyTorch on SynthRoad, mAP included."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from safemap_geo.data.synthroad.dataset import SynthRoad
from safemap_geo.deploy.graph import MapExportGraph
from safemap_geo.deploy.onnx import OnnxMapRunner, export_onnx
from safemap_geo.lit.metrics import decode_outputs, score

pytest.importorskip("onnxruntime", reason="the [export] extra (make install installs it)")

SIZE = (32, 96)


@pytest.fixture(scope="module")
def samples() -> dict:
    ds = SynthRoad("val", 3, image_size=SIZE)
    items = [ds[i] for i in range(len(ds))]
    return {
        "images": torch.stack([it["images"] for it in items]),
        "gt": [
            {"pts": [np.asarray(p, np.float64) for p in it["gt_pts"]], "labels": it["gt_labels"].numpy()}
            for it in items
        ],
    }


def _model(tiny_model, kind: str, **gpvr):
    model = tiny_model(kind, num_vec=6, gpvr=gpvr or None)  # on the shared 32 x 96 rig: SIZE
    with torch.no_grad():  # non-trivial weights: zero-initialised offsets would hide layout errors
        for p in model.parameters():
            p.add_(torch.randn_like(p) * 0.2)
    return model.eval()


@pytest.fixture(scope="module", params=["baseline", "safemap"])
def exported(request, tiny_model, tmp_path_factory):
    model = _model(tiny_model, request.param)
    path = export_onnx(
        MapExportGraph(model),
        tmp_path_factory.mktemp("onnx") / f"{request.param}.onnx",
        exporter="torchscript",
    )
    return request.param, model, OnnxMapRunner(path, threads=1)


def _mask(b: int, missing: list[int]) -> torch.Tensor:
    mask = torch.ones(b, 6, dtype=torch.bool)
    for i in range(b):  # every sample its own cameras: the graph serves any layout from the mask input
        mask[i, [(c + i) % 6 for c in missing]] = False
    return mask


@pytest.mark.parametrize("missing", [[], [0], [1, 4]], ids=["0-missing", "1-missing", "2-missing"])
def test_onnxruntime_matches_eager_on_synthroad(exported, samples, grid, missing):
    kind, model, runner = exported
    assert runner.kind == kind
    images = samples["images"]
    mask = _mask(len(images), missing)
    with torch.no_grad():
        eager = model(images, mask)
    logits, points = runner(images, mask)
    assert np.abs(eager["pred_logits"].numpy() - logits).max() <= 1e-4
    assert np.abs(eager["pred_points"].numpy() - points).max() <= 1e-4
    # the decoded vectors score the same through the evaluator, against the SynthRoad GT and against the eager
    # model's own confident vectors as GT (a non-trivial mAP, so a difference would show)
    dec_eager = decode_outputs(eager, grid, top_k=10)
    dec_ort = decode_outputs(
        {"pred_logits": torch.from_numpy(logits), "pred_points": torch.from_numpy(points)}, grid, top_k=10
    )
    pseudo = [{"pts": list(d["pts"][:4].astype(np.float64)), "labels": d["labels"][:4]} for d in dec_eager]
    for gt in (samples["gt"], pseudo):
        a, b = score(dec_eager, gt)["mAP"], score(dec_ort, gt)["mAP"]
        assert abs(a - b) <= 1e-3
    assert score(dec_ort, pseudo)["mAP"] > 0.3


def test_dynamic_batch_axis(exported, samples):
    _, model, runner = exported
    for b in (1, 3):
        images = samples["images"][:b]
        mask = _mask(b, [2])
        with torch.no_grad():
            eager = model(images, mask)
        logits, points = runner(images, mask)
        assert logits.shape[0] == b and np.abs(eager["pred_points"].numpy() - points).max() <= 1e-4


def test_runner_for_one_batch_size(exported, samples):
    _, _, runner = exported
    fixed = OnnxMapRunner(runner.path, threads=1, batch=2)
    images, mask = samples["images"][:2], _mask(2, [1])
    for a, b in zip(runner(images, mask), fixed(images, mask)):
        assert np.abs(a - b).max() <= 1e-5
    with pytest.raises(ValueError, match="serves batch 2"):
        fixed(samples["images"][:1])
    with pytest.raises(ValueError, match="batch must be >= 1"):
        OnnxMapRunner(runner.path, batch=0)


def test_runner_checks_inputs(exported, samples):
    _, _, runner = exported
    images = samples["images"][:1]
    with pytest.raises(ValueError, match=r"\(B, N, 3, H, W\)"):
        runner(images[:, :5])
    with pytest.raises(ValueError, match="NaN or inf"):
        runner(torch.full_like(images, float("nan")))
    with pytest.raises(ValueError, match="all views missing"):
        runner(images, torch.zeros(1, 6, dtype=torch.bool))
    with pytest.raises(ValueError, match="bool"):
        runner(images, torch.ones(1, 6))
    assert runner.threads == 1
    with pytest.raises(ValueError, match="threads must be >= 1"):
        OnnxMapRunner("unused.onnx", threads=0)


def test_max_missing_graph_refuses_larger_masks(tiny_model, samples, tmp_path):
    model = _model(tiny_model, "safemap")
    runner = OnnxMapRunner(
        export_onnx(MapExportGraph(model, max_missing=1), tmp_path / "m1.onnx", exporter="torchscript")
    )
    images, mask = samples["images"][:2], _mask(2, [3])
    with torch.no_grad():
        eager = model(images, mask)
    assert np.abs(eager["pred_logits"].numpy() - runner(images, mask)[0]).max() <= 1e-4
    with pytest.raises(ValueError, match="at most 1"):
        runner(images, _mask(2, [0, 3]))


@pytest.mark.parametrize("lift", ["gate", "observed"])
def test_reconstruction_lifted_as_its_own_evidence_exports(tiny_model, samples, tmp_path, lift):
    """SafeMap's ``gpvr.lift=gate|observed`` (observed and reconstructed views lifted apart), exported."""
    model = _model(tiny_model, "safemap", lift=lift)
    runner = OnnxMapRunner(
        export_onnx(MapExportGraph(model, max_missing=2), tmp_path / f"{lift}.onnx", exporter="torchscript")
    )
    images, mask = samples["images"], _mask(3, [1, 4])
    with torch.no_grad():
        eager = model(images, mask)
    logits, points = runner(images, mask)
    assert np.abs(eager["pred_logits"].numpy() - logits).max() <= 1e-4
    assert np.abs(eager["pred_points"].numpy() - points).max() <= 1e-4


def test_not_an_export(tmp_path):
    bad = tmp_path / "x.onnx"
    bad.write_bytes(b"not a model")
    with pytest.raises(ValueError, match="not a loadable ONNX model"):
        OnnxMapRunner(bad)
    with pytest.raises(ValueError, match="no such ONNX model"):
        OnnxMapRunner(tmp_path / "missing.onnx")


@pytest.mark.slow
def test_dynamo_exporter_matches_eager(tiny_model, samples, tmp_path):
    """The default (torch.export based) exporter gives the same graph: SafeMap, views missing, two batch
    sizes."""
    model = _model(tiny_model, "safemap")
    runner = OnnxMapRunner(
        export_onnx(MapExportGraph(model, max_missing=2), tmp_path / "d.onnx", exporter="dynamo")
    )
    for b, missing in ((1, [0]), (3, [1, 4])):
        images, mask = samples["images"][:b], _mask(b, missing)
        with torch.no_grad():
            eager = model(images, mask)
        logits, points = runner(images, mask)
        assert np.abs(eager["pred_logits"].numpy() - logits).max() <= 1e-4
        assert np.abs(eager["pred_points"].numpy() - points).max() <= 1e-4
    fixed = OnnxMapRunner(runner.path, batch=3)  # the dynamo export names its batch axis as well
    assert np.abs(fixed(images, mask)[1] - points).max() <= 1e-5
