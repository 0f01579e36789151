"""``safemap-export-onnx``: a safemap-train checkpoint (baseline or SafeMap) as an ONNX model.

Examples::

    safemap-export-onnx ckpt_path=runs/train/<run> out=model.onnx
    safemap-export-onnx ckpt_path=runs/x/checkpoints/last.ckpt out=safemap.onnx max_missing=1

The model is rebuilt from the run config saved in the checkpoint (as ``safemap-eval`` does), turned into the
static-shape inference graph of :mod:`safemap_geo.deploy.graph` (the view mask a graph input, G-PVR included)
and exported with :func:`safemap_geo.deploy.onnx.export_onnx`. With ``check=true`` onnxruntime and eager
PyTorch are compared on random images with 0, 1 and 2 views missing; the command fails above ``tol``. With
``speed.enabled=true`` both are then timed side by side on this machine (batch 1, one view missing,
``speed.threads`` threads each, interleaved rounds) and the ratio eager / onnxruntime is logged and written
to ``<out>.speed.json``.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import hydra
from omegaconf import DictConfig, OmegaConf

from safemap_geo.utils.logging import get_logger
from safemap_geo.utils.paths import config_dir

__all__ = ["check_parity", "export", "main", "report_speed"]

log = get_logger("safemap_geo.cli.export_onnx")


def check_parity(model: Any, runner: Any, seed: int = 0, batch: int = 2) -> dict[str, float]:
    """Max |onnxruntime - eager| of logits and points on random images, per number of missing views
    (0, 1, 2)."""
    import torch

    n = len(model.rig)
    h, w = model.rig.image_size
    g = torch.Generator().manual_seed(int(seed))
    images = torch.rand(batch, n, 3, h, w, generator=g)
    out = {}
    for k in (0, 1, 2):
        if k >= n or (runner.max_missing is not None and k > runner.max_missing):
            continue
        mask = torch.ones(batch, n, dtype=torch.bool)
        for i in range(batch):
            mask[i, torch.randperm(n, generator=g)[:k]] = False
        with torch.no_grad():
            eager = model(images, mask)
        logits, points = runner(images, mask)
        out[f"missing_{k}"] = max(
            float((eager["pred_logits"] - torch.from_numpy(logits)).abs().max()),
            float((eager["pred_points"] - torch.from_numpy(points)).abs().max()),
        )
    return out


def export(cfg: DictConfig) -> Path:
    """Export ``cfg.ckpt_path`` to ``cfg.out``; returns the written path."""
    if OmegaConf.is_missing(cfg, "ckpt_path"):
        raise ValueError(
            "ckpt_path is required: safemap-export-onnx ckpt_path=<checkpoint file or run directory>"
        )
    if cfg.exporter not in ("dynamo", "torchscript"):
        raise ValueError(f"exporter must be dynamo or torchscript, got {cfg.exporter!r}")
    from safemap_geo.deploy import MapExportGraph
    from safemap_geo.deploy.onnx import OnnxMapRunner, export_onnx, require_export_extra
    from safemap_geo.lit.evaluation import load_trained

    require_export_extra()
    model = load_trained(cfg.ckpt_path).model
    graph = MapExportGraph(model, max_missing=cfg.max_missing)
    path = export_onnx(graph, Path(str(cfg.out)), opset=int(cfg.opset), exporter=str(cfg.exporter))
    log.info("wrote %s (%s, %.1f MB)", path, graph.kind, path.stat().st_size / 1e6)
    if cfg.check:
        diffs = check_parity(model, OnnxMapRunner(path), seed=int(cfg.seed))
        log.info(
            "onnxruntime vs eager, max |diff| of logits and points: %s",
            ", ".join(f"{k.replace('_', ' ')} view(s) {v:.2e}" for k, v in diffs.items()),
        )
        worst = max(diffs.values())
        if not worst <= float(cfg.tol):
            raise ValueError(
                f"onnxruntime differs from eager PyTorch by {worst:.3g} > tol={cfg.tol} ({path})"
            )
    if cfg.speed.enabled:
        report_speed(model, path, int(cfg.speed.threads), int(cfg.speed.repeats))
    return path


def report_speed(model: Any, path: Path, threads: int, repeats: int) -> Path:
    """Time eager PyTorch against onnxruntime on this machine (``threads`` each, batch 1, one view missing),
    log the ratio and write it next to the model as ``<out>.speed.json``; returns that path."""
    import torch

    from safemap_geo.deploy.onnx import OnnxMapRunner
    from safemap_geo.deploy.timing import compare_speed
    from safemap_geo.utils.io import atomic_write_json

    if threads < 1 or repeats < 1:
        raise ValueError(f"speed.threads and speed.repeats must be >= 1, got {threads} and {repeats}")
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        report = compare_speed(model, OnnxMapRunner(path, threads=threads, batch=1), repeats=repeats)
    finally:
        torch.set_num_threads(before)
    log.info("%s", report.line())
    return atomic_write_json(path.with_suffix(".speed.json"), report.as_dict())


@hydra.main(version_base="1.3", config_path=str(config_dir()), config_name="export_onnx")
def main(cfg: DictConfig) -> None:
    try:
        export(cfg)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(2) from None


if __name__ == "__main__":
    main()
