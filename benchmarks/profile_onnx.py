"""Profile of the exported baseline in onnxruntime, and its session options compared side by side.

The baseline of ``bench_export.py`` (same rig, grid, seed and weights) is exported with the tracing exporter
and run at batch 1 with one view missing (cycling), one intra-op thread:

1. **profile**: onnxruntime's profiler (``SessionOptions.enable_profiling``) over ``--runs`` runs; each node's
   kernel time is its 20th percentile over the runs (robust to a shared machine's load). Prints the top
   nodes, the time share of each operator type and of each stage of the network (CNN, lifting, BEV
   encoder, decoder self-attention / cross-attention / FFN, heads), and of the shape operators;
2. **session options**: every variant of :data:`VARIANTS` is timed once per round, in a shuffled order,
   and reported as the median over rounds of its time divided by the reference's in the same round.

    python benchmarks/profile_onnx.py [--runs 30] [--rounds 30] [--image H W] [--resolution 1.2]
                                      [--json PATH]
"""

from __future__ import annotations

import argparse
import collections
import json
import random
import statistics
import sys
import tempfile
from pathlib import Path
from time import perf_counter

import numpy as np
from bench_export import _models  # the benchmark's models (this script's directory is on sys.path)

SHAPE_OPS = ("Shape", "Unsqueeze", "Squeeze", "Concat", "Reshape", "Slice", "Cast", "ConstantOfShape")
SHAPE_OPS += ("Expand", "Identity", "Range", "Equal", "Where", "NonZero", "CumSum")
#: session option variants: name -> (graph optimisation level, intra threads, inter threads, parallel,
#: memory pattern and arena, spinning); the first is the reference
VARIANTS = {
    "all_1thread": ("ORT_ENABLE_ALL", 1, 1, False, True, None),
    "extended_1thread": ("ORT_ENABLE_EXTENDED", 1, 1, False, True, None),
    "basic_1thread": ("ORT_ENABLE_BASIC", 1, 1, False, True, None),
    "all_no_mem_pattern": ("ORT_ENABLE_ALL", 1, 1, False, False, None),
    "all_2threads": ("ORT_ENABLE_ALL", 2, 1, False, True, None),
    "all_2threads_no_spin": ("ORT_ENABLE_ALL", 2, 1, False, True, "0"),
    "all_parallel_2inter": ("ORT_ENABLE_ALL", 1, 2, True, True, None),
}


def _parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=30, help="profiled runs")
    parser.add_argument("--rounds", type=int, default=30, help="timed rounds of the session options")
    parser.add_argument("--image", type=int, nargs=2, default=(128, 352), metavar=("H", "W"))
    parser.add_argument("--resolution", type=float, default=1.2, help="BEV cell size in metres")
    parser.add_argument("--top", type=int, default=15, help="nodes listed")
    parser.add_argument("--json", default=None, help="write the results here")
    return parser.parse_args(argv)


def _session(path: Path, variant: tuple, profile_prefix: str | None = None):
    """An onnxruntime CPU session of ``path`` with a :data:`VARIANTS` entry's options."""
    import onnxruntime as ort

    level, intra, inter, parallel, memory, spin = variant
    options = ort.SessionOptions()
    options.graph_optimization_level = getattr(ort.GraphOptimizationLevel, level)
    options.intra_op_num_threads, options.inter_op_num_threads = intra, inter
    options.execution_mode = ort.ExecutionMode.ORT_PARALLEL if parallel else ort.ExecutionMode.ORT_SEQUENTIAL
    options.enable_mem_pattern = options.enable_cpu_mem_arena = memory
    if spin is not None:
        options.add_session_config_entry("session.intra_op.allow_spinning", spin)
    if profile_prefix is not None:
        options.enable_profiling, options.profile_file_prefix = True, profile_prefix
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


def _feeds(images: np.ndarray, r: int) -> dict[str, np.ndarray]:
    mask = np.ones((1, images.shape[1]), dtype=bool)
    mask[0, r % images.shape[1]] = False
    return {"images": images, "view_mask": mask}


def stage_of(node: str) -> str:
    """The network stage of an exported node name (``/decoder/layers.1/ffn/...`` -> ``decoder ffn``)."""
    parts = node.strip("/").split("/")
    head = parts[0]
    if head in ("backbone", "neck"):
        return "CNN (backbone + neck)"
    if head in ("project", "lifter"):
        return "lifting"
    if head in ("down", "blocks", "skip", "reduce_extra", "reduce_norm"):
        return "BEV encoder"
    if head == "decoder" and len(parts) > 2 and parts[1].startswith("layers"):
        part = parts[2]
        if part == "self_attn" and len(parts) > 3 and parts[3] in ("inter", "intra"):
            return f"decoder self-attention ({parts[3]})"
        named = {"cross_attn": "decoder cross-attention", "ffn": "decoder FFN"}
        return named.get(part, "decoder norms, adds")
    if head == "decoder":
        return "decoder heads, queries"
    return "other (input normalisation, layout reorders)"


def profile(path: Path, images: np.ndarray, runs: int, tmp: str) -> tuple[dict[str, float], dict[str, str]]:
    """(node -> 20th-percentile kernel microseconds over ``runs`` runs, node -> operator type)."""
    session = _session(path, VARIANTS["all_1thread"], profile_prefix=str(Path(tmp) / "profile"))
    for r in range(runs):
        session.run(None, _feeds(images, r))
    events = json.loads(Path(session.end_profiling()).read_text())
    times: dict[str, list[float]] = collections.defaultdict(list)
    ops: dict[str, str] = {}
    for e in events:
        if e.get("cat") == "Node" and e["name"].endswith("_kernel_time"):
            name = e["name"][: -len("_kernel_time")]
            times[name].append(float(e["dur"]))
            ops[name] = e["args"]["op_name"]
    return {k: float(np.percentile(v, 20)) for k, v in times.items()}, ops


def shares(node_us: dict[str, float], ops: dict[str, str]) -> dict[str, dict[str, float]]:
    """Milliseconds per stage, per operator type and of the shape operators, from :func:`profile`."""
    stage: dict[str, float] = collections.defaultdict(float)
    op: dict[str, float] = collections.defaultdict(float)
    for k, v in node_us.items():
        stage[stage_of(k)] += v / 1e3
        op[ops[k]] += v / 1e3
    shape_ms = sum(v for k, v in node_us.items() if ops[k] in SHAPE_OPS) / 1e3
    order = lambda d: dict(sorted(d.items(), key=lambda kv: -kv[1]))  # noqa: E731
    return {"stage": order(stage), "op": order(op), "shape_ops": {"all": shape_ms}}


def compare_options(path: Path, images: np.ndarray, rounds: int) -> dict[str, dict[str, float]]:
    """Each variant's median time and median paired ratio to the first variant (shuffled round-robin)."""
    sessions = {k: _session(path, v) for k, v in VARIANTS.items()}
    times: dict[str, list[float]] = {k: [] for k in sessions}
    rng = random.Random(0)
    for r in range(-2, rounds):
        order = list(sessions.items())
        rng.shuffle(order)
        for name, session in order:
            start = perf_counter()
            session.run(None, _feeds(images, r))
            if r >= 0:
                times[name].append(perf_counter() - start)
    ref = times[next(iter(VARIANTS))]
    return {
        k: {
            "median_ms": statistics.median(v) * 1e3,
            "paired_ratio": statistics.median(a / b for a, b in zip(v, ref)),
        }
        for k, v in times.items()
    }


def _print(total_ms: float, node_us: dict, ops: dict, parts: dict, options: dict, top: int) -> None:
    print(f"profile: {len(node_us)} nodes, sum of per-node kernel times (p20) {total_ms:.1f} ms")
    for k, v in sorted(node_us.items(), key=lambda kv: -kv[1])[:top]:
        print(f"  {k[:72]:72s} {ops[k]:18s} {v / 1e3:7.2f} ms {100 * v / 1e3 / total_ms:5.1f} %")
    for title in ("stage", "op"):
        print(f"by {title}:")
        for k, v in list(parts[title].items())[:14]:
            print(f"  {k:44s} {v:7.2f} ms {100 * v / total_ms:5.1f} %")
    shape = parts["shape_ops"]["all"]
    print(f"shape operators ({', '.join(SHAPE_OPS[:4])}, ...): {shape:.2f} ms {100 * shape / total_ms:.1f} %")
    print("session options (median ms; median of per-round time / all_1thread):")
    for k, v in options.items():
        print(f"  {k:24s} {v['median_ms']:8.1f} ms  {v['paired_ratio']:6.3f}")


def main(argv: list[str] | None = None) -> int:
    args = _parse_args(argv)
    try:
        from safemap_geo.deploy import MapExportGraph
        from safemap_geo.deploy.onnx import export_onnx
    except ImportError as e:  # pragma: no cover - the [export] extra
        print(f"profile_onnx: {e}; pip install 'safemap-geo[export]'", file=sys.stderr)
        return 1
    _, baseline, _ = _models(args.image, args.resolution)
    images = np.random.default_rng(0).random((1, len(baseline.rig), 3, *args.image), dtype=np.float32)
    with tempfile.TemporaryDirectory() as tmp:
        path = export_onnx(MapExportGraph(baseline), Path(tmp) / "b.onnx", exporter="torchscript")
        node_us, ops = profile(path, images, args.runs, tmp)
        options = compare_options(path, images, args.rounds)
    total_ms = sum(node_us.values()) / 1e3
    parts = shares(node_us, ops)
    _print(total_ms, node_us, ops, parts, options, args.top)
    if args.json:
        top = dict(sorted(node_us.items(), key=lambda kv: -kv[1])[: args.top])
        out = {"total_ms": total_ms, "top_nodes_ms": {k: v / 1e3 for k, v in top.items()}, **parts}
        Path(args.json).write_text(json.dumps({**out, "options": options}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
