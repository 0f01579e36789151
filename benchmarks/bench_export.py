"""Benchmark of the ONNX export: onnxruntime against eager PyTorch, baseline and SafeMap, one view missing.

Default configuration (the project's, conf/model/maptr_lite.yaml and safemap.yaml): nuScenes rig at
128 x 352 images, 50 x 25 BEV (1.2 m), batch 1, one thread (``torch.set_num_threads(1)``, onnxruntime
``intra_op_num_threads=1``, the session specialised to batch 1: ``OnnxMapRunner(batch=1)``), the same
weights for both models (SafeMap's base is the baseline's). Both models are exported in this process
(:mod:`safemap_geo.deploy`); SafeMap twice, as the default graph that serves any mask
(``max_missing = N - 1``) and as a graph for at most one missing view (``max_missing=1``). Every case is
timed once per round, round-robin, with the missing camera cycling over the rig (every view present with
``--all-views``), so drifting load hits all alike; reported times are medians over rounds
(:func:`safemap_geo.deploy.timing.interleaved_median_ms`). Prints the ratios

- eager / onnxruntime for the baseline (target >= 1.5),
- SafeMap / baseline in onnxruntime with one view missing (target <= 1.03), for both SafeMap graphs,

and exits 1 when ``--check`` is given and a target is missed.

    python benchmarks/bench_export.py [--quick] [--repeats 30] [--image H W] [--resolution 1.2]
                                      [--exporter torchscript|dynamo] [--all-views] [--json PATH] [--check]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import torch

from safemap_geo.geometry import BevGrid, CameraRig
from safemap_geo.models.maptr import MapTRLite
from safemap_geo.models.safemap import SafeMap

TARGETS = {"ort_speedup_baseline": 1.5, "safemap_over_baseline_ort": 1.03}
#: the target each reported ratio is checked against, as printed
TARGET_TEXT = {
    "ort_speedup_baseline": ">= 1.5",
    "safemap_over_baseline_ort": "<= 1.03",
    "safemap_m1_over_baseline_ort": "<= 1.03",
}


def _parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer rounds (10)")
    parser.add_argument("--repeats", type=int, default=30, help="timed rounds")
    parser.add_argument("--warmup", type=int, default=3)
    parser.add_argument("--image", type=int, nargs=2, default=(128, 352), metavar=("H", "W"))
    parser.add_argument("--resolution", type=float, default=1.2, help="BEV cell size in metres")
    parser.add_argument("--exporter", default="torchscript", choices=("torchscript", "dynamo"))
    parser.add_argument("--all-views", action="store_true", help="time with every view present")
    parser.add_argument("--json", default=None, help="write the results here")
    parser.add_argument("--check", action="store_true", help="exit 1 when a target is missed")
    return parser.parse_args(argv)


def _models(image: tuple[int, int], resolution: float) -> tuple[BevGrid, MapTRLite, SafeMap]:
    """(grid, baseline, SafeMap on the baseline's weights), both in eval mode, on the nuScenes rig."""
    rig = CameraRig.nuscenes(tuple(image)).to(dtype=torch.float32)
    grid = BevGrid(resolution=resolution)
    torch.manual_seed(0)
    baseline = MapTRLite(rig, grid).eval()
    safemap = SafeMap(rig, grid).eval()
    safemap.load_state_dict(baseline.state_dict(), strict=False)
    return grid, baseline, safemap


def _ratios(med: dict[str, float]) -> dict[str, float]:
    """The reported ratios of the median times."""
    return {
        "ort_speedup_baseline": med["eager_baseline"] / med["ort_baseline"],
        "ort_speedup_safemap": med["eager_safemap"] / med["ort_safemap"],
        "safemap_over_baseline_ort": med["ort_safemap"] / med["ort_baseline"],
        "safemap_m1_over_baseline_ort": med["ort_safemap_m1"] / med["ort_baseline"],
        "safemap_over_baseline_eager": med["eager_safemap"] / med["eager_baseline"],
    }


def _checks(ratios: dict[str, float]) -> dict[str, bool]:
    """Each target ratio: met or not."""
    return {
        "ort_speedup_baseline": ratios["ort_speedup_baseline"] >= TARGETS["ort_speedup_baseline"],
        "safemap_over_baseline_ort": ratios["safemap_over_baseline_ort"]
        <= TARGETS["safemap_over_baseline_ort"],
        "safemap_m1_over_baseline_ort": ratios["safemap_m1_over_baseline_ort"]
        <= TARGETS["safemap_over_baseline_ort"],
    }


def _print_report(
    args: argparse.Namespace,
    grid: BevGrid,
    repeats: int,
    export_s: float,
    med: dict[str, float],
    ratios: dict[str, float],
    checks: dict[str, bool],
) -> None:
    print(
        f"ONNX export vs eager PyTorch: {args.image[0]}x{args.image[1]} images, "
        f"{grid.shape[1]}x{grid.shape[0]} BEV, "
        f"batch 1, 1 thread, {'all views' if args.all_views else 'one view missing'}, {repeats} rounds "
        f"({args.exporter} exporter, export "
        f"{export_s:.0f} s)"
    )
    for k, v in med.items():
        print(f"  {k:18s} median {v:8.2f} ms")
    for k, v in ratios.items():
        target = TARGET_TEXT.get(k)
        verdict = "" if target is None else f"  (target {target}: {'met' if checks[k] else 'MISSED'})"
        print(f"  {k:30s} {v:6.3f}{verdict}")


def _write_json(
    args: argparse.Namespace,
    repeats: int,
    med: dict[str, float],
    ratios: dict[str, float],
    checks: dict[str, bool],
) -> None:
    Path(args.json).write_text(
        json.dumps(
            {
                "median_ms": med,
                "ratios": ratios,
                "checks": checks,
                "repeats": repeats,
                "image": list(args.image),
                "resolution": args.resolution,
                "exporter": args.exporter,
                "all_views": args.all_views,
            },
            indent=2,
        )
    )


def main(argv: list[str] | None = None) -> int:
    args = _parse_args(argv)
    try:
        from safemap_geo.deploy import MapExportGraph
        from safemap_geo.deploy.onnx import OnnxMapRunner, export_onnx
        from safemap_geo.deploy.timing import interleaved_median_ms
    except ImportError as e:  # pragma: no cover - the [export] extra
        print(f"bench_export: {e}; pip install 'safemap-geo[export]'", file=sys.stderr)
        return 1
    repeats = 10 if args.quick else args.repeats
    torch.set_num_threads(1)
    grid, baseline, safemap = _models(args.image, args.resolution)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        exporter = args.exporter
        graphs = {
            "baseline": MapExportGraph(baseline),
            "safemap": MapExportGraph(safemap),
            "safemap_m1": MapExportGraph(safemap, max_missing=1),
        }
        runners = {
            k: OnnxMapRunner(export_onnx(g, Path(tmp) / f"{k}.onnx", exporter=exporter), threads=1, batch=1)
            for k, g in graphs.items()
        }
        export_s = time.perf_counter() - t0
    n = len(baseline.rig)
    images = torch.rand(1, n, 3, *args.image, generator=torch.Generator().manual_seed(0))
    cases = {
        "eager_baseline": lambda m: baseline(images, m),
        "eager_safemap": lambda m: safemap(images, m),
        "ort_baseline": lambda m: runners["baseline"](images, m),
        "ort_safemap": lambda m: runners["safemap"](images, m),
        "ort_safemap_m1": lambda m: runners["safemap_m1"](images, m),
    }
    med = interleaved_median_ms(cases, n, args.warmup, repeats, missing=not args.all_views)
    ratios = _ratios(med)
    checks = _checks(ratios)
    _print_report(args, grid, repeats, export_s, med, ratios, checks)
    if args.json:
        _write_json(args, repeats, med, ratios, checks)
    return 1 if args.check and not all(checks.values()) else 0


if __name__ == "__main__":
    sys.exit(main())
