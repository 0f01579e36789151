"""Roofline of a MapTRLite training step: FLOPs and time per stage against this CPU's dense-GEMM rate.

The same process measures the machine's dense float32 GEMM rate (``torch.matmul`` of square matrices, a few
sizes, the best of several repeats, before and after the training steps, with the thread count the training
uses) and takes the best size as the limit. It runs the training step of ``bench_model.py`` (same model,
batch, loss and gradient clipping; AdamW fused, as conf/train.yaml) cut into stages at the network's
submodules: ``backbone+neck`` (``model.backbone``, ``model.neck``), ``lift`` (``bev_encoder.project_pv`` and
the sparse ``bev_encoder.lifter``), ``BEV encoder`` (``bev_encoder.encode``, the BEV U-Net), ``decoder``
(``model.decoder``), ``loss`` (``MapCriterion``: Hungarian matching on CPU and the losses) and ``optimiser``
(gradient clipping and ``AdamW.step``). Every stage's input is a detached copy of the previous stage's
output, so its forward and its backward run, and are timed and counted, on their own: the backward goes loss
-> decoder -> BEV encoder -> lift -> backbone+neck, each fed the gradient of its output that the next stage
left on the detached copy; the parameters get the gradients of one ``loss.backward()``.

FLOPs: each stage's forward and backward run once under its own ``torch.utils.flop_counter.FlopCounterMode``
(matrix products, convolutions, attention; element-wise ops, ``grid_sample``, the matching and the optimiser
are not counted). One counter's per-module totals are not used: in the backward a module counts as entered
until all its inputs have their gradients, so ``MapCriterion``, whose input dict holds ``bev``, is charged
the whole decoder backward. The counter counts the lift's sparse CSR
products as dense products of their shape; the lift's FLOPs replace those with ``2 * nnz * columns`` per
product (forward ``S @ x``, backward ``S^T @ g``), from the tap matrices' nnz. Time: ``time.perf_counter``
around each stage's forward and backward, the median over the timed steps; each timed step is followed by an
unstaged one (``bench_model.train_step``), timed too, to show what the staging costs.

    python benchmarks/bench_roofline.py [--quick] [--batch 4] [--image H W] [--resolution 1.2]
        [--threads N] [--steps N] [--model-args JSON] [--out FILE.json]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import statistics
import sys
import time
from collections.abc import Callable, Iterator

import torch

# bench_model lies beside this script (its directory is on sys.path)
from bench_model import CLIP_NORM, TrainSetup, add_training_arguments, build_training, train_step
from torch.utils.flop_counter import FlopCounterMode

from safemap_geo.utils.io import atomic_write_json

STAGES = ("backbone+neck", "lift", "BEV encoder", "decoder", "loss", "optimiser")
PHASES = ("fwd", "bwd")  # the network stages' phases; the optimiser's is "step"
GEMM_SIZES, GEMM_SIZES_QUICK = (256, 512, 1024, 2048), (256, 512, 1024)

#: a meter: (stage, phase) -> a context manager around that part of the step
Meter = Callable[[str, str], contextlib.AbstractContextManager]


def gemm_rate(sizes: tuple[int, ...], repeats: int) -> dict[int, float]:
    """GFLOP/s of ``torch.matmul`` of (n, n) float32 matrices per size n (``2 n^3`` FLOPs), best of
    ``repeats`` after one warm-up product."""
    if not sizes or min(sizes) < 1 or repeats < 1:
        raise ValueError(f"sizes must be positive and repeats >= 1, got {sizes}, {repeats}")
    gen = torch.Generator().manual_seed(0)
    rates = {}
    for n in sizes:
        a, b = torch.rand(n, n, generator=gen), torch.rand(n, n, generator=gen)
        out = torch.empty(n, n)
        torch.matmul(a, b, out=out)
        best = float("inf")
        for _ in range(repeats):
            t0 = time.perf_counter()
            torch.matmul(a, b, out=out)
            best = min(best, time.perf_counter() - t0)
        rates[n] = 2 * n**3 / best / 1e9
    return rates


def _detached(tree):
    """A copy of a (nested dict / list of) tensors with every non-leaf tensor that requires grad replaced by a
    detached leaf that requires grad; returns ``(copy, [(original, leaf), ...])``."""
    pairs = []

    def walk(x):
        if isinstance(x, dict):
            return {k: walk(v) for k, v in x.items()}
        if isinstance(x, list | tuple):
            return type(x)(walk(v) for v in x)
        if isinstance(x, torch.Tensor) and x.requires_grad and x.grad_fn is not None:
            leaf = x.detach().requires_grad_()
            pairs.append((x, leaf))
            return leaf
        return x

    return walk(tree), pairs


def _backward(pairs: list[tuple[torch.Tensor, torch.Tensor]]) -> None:
    """Back-propagate the gradients left on the detached leaves into their originals' graph."""
    live = [(x, leaf.grad) for x, leaf in pairs if leaf.grad is not None]
    if live:
        torch.autograd.backward([x for x, _ in live], [g for _, g in live])


def staged_step(setup: TrainSetup, meter: Meter) -> float:
    """One training step cut into :data:`STAGES`, each forward and backward inside ``meter(stage, phase)``;
    the loss. Same computation as ``bench_model.train_step`` (input checks aside)."""
    model, enc = setup.model, setup.model.bev_encoder
    setup.optim.zero_grad(set_to_none=True)
    with meter("backbone+neck", "fwd"):
        pv = model.extract_pv(setup.images)
    pv_in, pv_pairs = _detached(pv)
    with meter("lift", "fwd"):
        lifted = enc.lift(pv_in)
    lifted_in, lift_pairs = _detached(lifted)
    with meter("BEV encoder", "fwd"):
        bev = enc.encode(*lifted_in)
    bev_in, bev_pairs = _detached(bev)
    with meter("decoder", "fwd"):
        out = model.decode(bev_in)
    out_in, out_pairs = _detached(out)
    with meter("loss", "fwd"):
        losses = setup.criterion(out_in, setup.targets())
    with meter("loss", "bwd"):
        losses["loss"].backward()
    for stage, pairs in (
        ("decoder", out_pairs),
        ("BEV encoder", bev_pairs),
        ("lift", lift_pairs),
        ("backbone+neck", pv_pairs),
    ):
        with meter(stage, "bwd"):
            _backward(pairs)
    with meter("optimiser", "step"):
        torch.nn.utils.clip_grad_norm_(model.parameters(), CLIP_NORM)
        setup.optim.step()
    return float(losses["loss"].detach())


def count_flops(setup: TrainSetup) -> dict[tuple[str, str], int]:
    """FLOPs ``FlopCounterMode`` counts per (stage, phase) in one staged step (the lift's sparse products at
    their dense size)."""
    counts: dict[tuple[str, str], int] = {}

    @contextlib.contextmanager
    def meter(stage: str, phase: str) -> Iterator[None]:
        with FlopCounterMode(display=False) as counter:
            yield
        counts[stage, phase] = counts.get((stage, phase), 0) + counter.get_total_flops()

    staged_step(setup, meter)
    return counts


def time_stages(
    setup: TrainSetup, steps: int, warmup: int = 2
) -> tuple[dict[tuple[str, str], float], list[float]]:
    """Median seconds per (stage, phase) over ``steps`` staged steps after ``warmup`` ones, and the seconds of
    ``steps`` unstaged steps (``bench_model.train_step``), each run right after a staged one (so both see the
    same load on a shared machine)."""
    samples: dict[tuple[str, str], list[float]] = {}
    plain = []

    @contextlib.contextmanager
    def meter(stage: str, phase: str) -> Iterator[None]:
        t0 = time.perf_counter()
        yield
        samples.setdefault((stage, phase), []).append(time.perf_counter() - t0)

    for _ in range(warmup):
        staged_step(setup, lambda stage, phase: contextlib.nullcontext())
    for _ in range(steps):
        staged_step(setup, meter)
        t0 = time.perf_counter()
        train_step(setup)
        plain.append(time.perf_counter() - t0)
    return {key: statistics.median(v) for key, v in samples.items()}, plain


def lift_sparse_flops(setup: TrainSetup) -> dict[str, int]:
    """The lift's sparse products in one direction: ``nnz`` (all heights), the FLOPs they do
    (``2 * nnz * B * C``) and the FLOPs of dense products of their shape (what the counter counts)."""
    model = setup.model
    lifter, mid = model.bev_encoder.lifter, model.bev_encoder.mid_channels
    b = setup.images.shape[0]
    h, w = (s // model.pv_stride for s in setup.images.shape[-2:])
    mats = lifter.tap_matrices(h, w, setup.images.device, setup.images.dtype)
    nnz = sum(int(s.values().numel()) for s, _ in mats)
    dense = sum(2 * s.shape[0] * s.shape[1] * b * mid for s, _ in mats)
    return {"nnz": nnz, "actual": 2 * nnz * b * mid, "dense_equivalent": dense}


def corrected_flops(counts: dict[tuple[str, str], int], sparse: dict[str, int]) -> dict[tuple[str, str], int]:
    """``counts`` with the lift's sparse products at their real FLOPs, both directions."""
    out = dict(counts)
    for phase in PHASES:
        rest = counts["lift", phase] - sparse["dense_equivalent"]
        if rest < 0:
            raise RuntimeError(
                f"the FLOP counter's lift {phase} ({counts['lift', phase]}) is below the dense size of its "
                f"sparse products ({sparse['dense_equivalent']}): the counter no longer counts them densely"
            )
        out["lift", phase] = rest + sparse["actual"]
    return out


def roofline_rows(
    flops: dict[tuple[str, str], int], seconds: dict[tuple[str, str], float], peak_gflops: float
) -> list[dict]:
    """One row per stage of :data:`STAGES` and a ``total`` row: GFLOP (``gflop_fwd``, ``gflop_bwd``, all),
    ms (``ms_fwd``, ``ms_bwd``: None for a stage without that phase; ``ms``: all its phases), achieved
    GFLOP/s and its fraction of ``peak_gflops`` (both None where no FLOP is counted)."""
    if peak_gflops <= 0:
        raise ValueError(f"peak_gflops must be positive, got {peak_gflops}")
    rows = []
    for stage in (*STAGES, "total"):
        names = STAGES if stage == "total" else (stage,)
        row: dict = {"stage": stage}
        for phase in PHASES:
            keys = [(name, phase) for name in names]
            row[f"gflop_{phase}"] = sum(flops.get(k, 0) for k in keys) / 1e9
            timed = [seconds[k] for k in keys if k in seconds]
            row[f"ms_{phase}"] = sum(timed) * 1e3 if timed else None
        row["gflop"] = sum(v for (name, _), v in flops.items() if name in names) / 1e9
        row["ms"] = sum(v for (name, _), v in seconds.items() if name in names) * 1e3
        rate = row["gflop"] / (row["ms"] / 1e3) if row["gflop"] > 0 and row["ms"] > 0 else None
        row["gflops"], row["fraction"] = rate, None if rate is None else rate / peak_gflops
        rows.append(row)
    return rows


def marks(rows: list[dict]) -> dict[str, str]:
    """``furthest``: the stage with counted FLOPs at the lowest fraction of the GEMM rate; ``slowest``: the
    stage that takes the most time."""
    stages = [r for r in rows if r["stage"] != "total"]
    counted = [r for r in stages if r["fraction"] is not None]
    if not stages or not counted:
        raise ValueError("no stage with counted FLOPs")
    return {
        "furthest": min(counted, key=lambda r: r["fraction"])["stage"],
        "slowest": max(stages, key=lambda r: r["ms"])["stage"],
    }


def format_table(rows: list[dict], mark: dict[str, str]) -> str:
    """The rows as a fixed-width text table, the furthest and the slowest stage marked."""
    head = f"{'stage':<14}{'GFLOP':>9}{'fwd ms':>9}{'bwd ms':>9}{'ms':>9}{'GFLOP/s':>10}{'of GEMM':>9}  note"
    lines = [head, "-" * len(head)]
    for r in rows:
        note = [k for k, v in mark.items() if v == r["stage"]]
        rate = "-" if r["gflops"] is None else f"{r['gflops']:.1f}"
        frac = "-" if r["fraction"] is None else f"{100 * r['fraction']:.1f}%"
        if r["stage"] == "total":
            lines.append("-" * len(head))
        fwd, bwd = ("-" if r[k] is None else f"{r[k]:.1f}" for k in ("ms_fwd", "ms_bwd"))
        lines.append(
            f"{r['stage']:<14}{r['gflop']:>9.3f}{fwd:>9}{bwd:>9}{r['ms']:>9.1f}{rate:>10}{frac:>9}  "
            f"{', '.join(note)}".rstrip()
        )
    return "\n".join(lines)


def _parse(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer steps, GEMM sizes and repeats")
    add_training_arguments(parser)
    parser.add_argument("--out", default=None, help="write the table and the GEMM rates here as JSON")
    args = parser.parse_args(argv)
    if args.batch < 1 or (args.steps is not None and args.steps < 1):
        parser.error(f"--batch and --steps must be >= 1, got {args.batch}, {args.steps}")
    return args


def measure(args: argparse.Namespace) -> dict:
    """The GEMM rates, the FLOPs and times of the staged step and the table rows, as one JSON-able dict."""
    steps = args.steps or (3 if args.quick else 10)
    sizes, repeats = (GEMM_SIZES_QUICK, 10) if args.quick else (GEMM_SIZES, 20)
    gemm_before = gemm_rate(sizes, repeats)
    model_args = json.loads(args.model_args)
    setup = build_training(args.batch, tuple(args.image), args.resolution, model_args, fused=True)
    sparse = lift_sparse_flops(setup)
    counted = count_flops(setup)
    with FlopCounterMode(display=False) as whole:
        train_step(setup)
    seconds, plain = time_stages(setup, steps)
    # the GEMM rate before and after the steps, the better of the two per size (less exposed to other load)
    gemm = {n: max(g, gemm_before[n]) for n, g in gemm_rate(sizes, repeats).items()}
    peak = max(gemm.values())
    rows = roofline_rows(corrected_flops(counted, sparse), seconds, peak)
    return {
        "machine": {
            "cpus": os.cpu_count(),
            "torch_threads": torch.get_num_threads(),
            "torch": torch.__version__,
        },
        "config": {
            "batch": args.batch,
            "image": list(args.image),
            "resolution": args.resolution,
            "bev": list(setup.grid.shape),
            "model_args": model_args,
            "steps": steps,
        },
        "gemm_gflops": {str(n): g for n, g in gemm.items()},
        "gemm_peak_gflops": peak,
        "rows": rows,
        **marks(rows),
        "lift_sparse": sparse,
        "unstaged_step_ms": {"median": statistics.median(plain) * 1e3, "best": min(plain) * 1e3},
        "unstaged_counted_gflop": whole.get_total_flops() / 1e9,
        "staged_counted_gflop": sum(counted.values()) / 1e9,
    }


def report(result: dict) -> str:
    """The printed report of :func:`measure`'s result."""
    m, c, sp, un = result["machine"], result["config"], result["lift_sparse"], result["unstaged_step_ms"]
    rates = ", ".join(f"{n}: {g:.1f}" for n, g in result["gemm_gflops"].items())
    return "\n".join(
        [
            f"machine: {m['cpus']} CPUs, torch {m['torch']}, {m['torch_threads']} torch threads",
            f"dense GEMM GFLOP/s (float32 n x n matmul, best of repeats before and after the steps): {rates}",
            f"GEMM limit: {result['gemm_peak_gflops']:.1f} GFLOP/s",
            f"MapTRLite training step, batch {c['batch']}, images {c['image'][0]}x{c['image'][1]}, BEV "
            f"{tuple(c['bev'])}, AdamW fused; ms: median of {c['steps']} staged steps",
            format_table(result["rows"], {k: result[k] for k in ("furthest", "slowest")}),
            f"lift: the counter counts its sparse products as dense ({sp['dense_equivalent'] / 1e9:.3f} "
            f"GFLOP each way); counted here from the tap matrices' nnz ({sp['nnz']}): "
            f"{sp['actual'] / 1e9:.4f} GFLOP each way",
            "not counted: element-wise ops, grid_sample (decoder cross-attention), the Hungarian matching "
            "(scipy), the optimiser",
            f"unstaged step: {un['median']:.1f} ms median, {un['best']:.1f} ms best of {c['steps']}; its "
            f"counter total {result['unstaged_counted_gflop']:.3f} GFLOP (the staged step's before the "
            f"lift's correction: {result['staged_counted_gflop']:.3f})",
            f"furthest from the GEMM rate: {result['furthest']}; most time: {result['slowest']}",
        ]
    )


def main(argv: list[str] | None = None) -> int:
    args = _parse(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    result = measure(args)
    print(report(result))
    if args.out:
        atomic_write_json(args.out, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
