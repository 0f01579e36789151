"""Benchmark of SafeMap's inference cost against the MapTRLite baseline, in one process, same weights.

Default configuration (the project's, conf/model/safemap.yaml over maptr_lite.yaml): nuScenes rig at
128 x 352 images, 50 x 25 BEV (1.2 m, the training default), batch 1, eval mode under
``torch.inference_mode``. Conditions:
``full`` (every view present) and ``missing`` (one view missing, cycling over the cameras). The four
(model, condition) cases are timed round-robin, so drifting machine load hits them alike; each reported time
is a median (minima are reported too), and the baseline is timed twice per round as an A/A control whose
ratio shows the noise floor of the machine. Prints the latency ratios SafeMap / baseline (targets: <= 1.01
full, <= 1.03 one missing), the G-PVR time alone and the parameter overhead; exits 1 when ``--check`` is given
and a target is missed.

    python benchmarks/bench_safemap.py [--quick] [--repeats 30] [--sampler image|ray|uniform|mean]
                                       [--gpvr num_blocks=1 ...] [--image H W] [--resolution 1.2] [--batch 1]
                                       [--threads N] [--json PATH] [--clock wall|cpu] [--check]
                                       [--ckpt runs/.../last.ckpt]

``--ckpt`` times a trained SafeMap checkpoint (its rig, grid and G-PVR options) against a MapTRLite built with
the same settings and weights: G-PVR's cost depends a little on the learnt sampling offsets (the inference
panorama is cropped to the columns the sampling points read).
"""

from __future__ import annotations

import argparse
import ast
import json
import statistics
import sys
import time

import torch

from safemap_geo.geometry import BevGrid, CameraRig
from safemap_geo.models.maptr import MapTRLite
from safemap_geo.models.safemap import SafeMap

TARGETS = {"full": 1.01, "missing": 1.03}


def _from_checkpoint(path: str) -> tuple[SafeMap, MapTRLite, dict]:
    """(SafeMap of the checkpoint, MapTRLite with the same settings and weights, G-PVR options)."""
    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    from safemap_geo.lit.evaluation import load_trained

    trained = load_trained(path)
    safemap, saved = trained.model, trained.saved
    if not isinstance(safemap, SafeMap) or safemap.gpvr is None:
        raise SystemExit(f"--ckpt {path}: not a SafeMap checkpoint with G-PVR on")
    base_cfg = OmegaConf.to_container(saved.model, resolve=True)
    for key in ("gpvr", "dbevc", "shared_pv", "init_from"):
        base_cfg.pop(key, None)
    base_cfg["_target_"] = "safemap_geo.models.maptr.MapTRLite"
    baseline = instantiate(OmegaConf.create(base_cfg))
    baseline.load_state_dict({k: v for k, v in safemap.state_dict().items() if not k.startswith("gpvr.")})
    opts = OmegaConf.to_container(saved.model.gpvr, resolve=True)
    return safemap, baseline, opts


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats (8)")
    parser.add_argument("--repeats", type=int, default=None, help="timed rounds (default 30, 8 with --quick)")
    parser.add_argument("--warmup", type=int, default=3)
    parser.add_argument("--sampler", default="image", choices=["image", "ray", "uniform", "mean"])
    parser.add_argument(
        "--gpvr",
        nargs="*",
        default=[],
        metavar="KEY=VALUE",
        help="other G-PVR options, e.g. num_blocks=1 num_points=4 (values parsed as Python literals)",
    )
    parser.add_argument("--image", type=int, nargs=2, default=(128, 352), metavar=("H", "W"))
    parser.add_argument(
        "--resolution",
        type=float,
        default=1.2,
        help="BEV cell size in metres (default 1.2, the training default)",
    )
    parser.add_argument("--batch", type=int, default=1)
    parser.add_argument("--threads", type=int, default=None, help="torch.set_num_threads (default: torch's)")
    parser.add_argument("--device", default="cpu")
    parser.add_argument(
        "--ckpt",
        default=None,
        help="a SafeMap checkpoint of safemap-train (overrides --sampler, --gpvr, --image and --resolution)",
    )
    parser.add_argument("--json", default=None, help="write the results here as JSON")
    parser.add_argument("--check", action="store_true", help="exit 1 when a latency target is missed")
    parser.add_argument(
        "--clock",
        default="wall",
        choices=["wall", "cpu"],
        help="wall: time.perf_counter; cpu: process CPU time (with --threads 1 it is less "
        "sensitive to other processes on a shared machine)",
    )
    return parser


def _gpvr_options(parser: argparse.ArgumentParser, sampler: str, items: list[str]) -> dict:
    """G-PVR options: ``sampler`` and the ``--gpvr KEY=VALUE`` items, values read as Python literals."""
    gpvr_opts = {"sampler": sampler}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            parser.error(f"--gpvr takes KEY=VALUE items, got {item!r}")
        try:
            gpvr_opts[key] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            gpvr_opts[key] = value
    return gpvr_opts


def _models(
    parser: argparse.ArgumentParser, args: argparse.Namespace, device: torch.device
) -> tuple[SafeMap, MapTRLite, dict]:
    """(SafeMap, MapTRLite with its weights but G-PVR's, G-PVR options), in eval mode on ``device``: from
    ``--ckpt`` (``args.image`` becomes the checkpoint's) or built from the options."""
    if args.ckpt:
        safemap, baseline, gpvr_opts = _from_checkpoint(args.ckpt)
        safemap, baseline = safemap.to(device).eval(), baseline.to(device).eval()
        args.image = tuple(safemap.rig.image_size)
        return safemap, baseline, gpvr_opts
    rig = CameraRig.nuscenes(tuple(args.image)).to(dtype=torch.float32)
    grid = BevGrid(resolution=args.resolution)
    gpvr_opts = _gpvr_options(parser, args.sampler, args.gpvr)
    safemap = SafeMap(rig, grid, gpvr=gpvr_opts).to(device).eval()
    baseline = MapTRLite(rig, grid).to(device).eval()
    baseline.load_state_dict({k: v for k, v in safemap.state_dict().items() if not k.startswith("gpvr.")})
    return safemap, baseline, gpvr_opts


def _view_masks(b: int, n: int, device: torch.device) -> tuple[torch.Tensor, list[torch.Tensor]]:
    """(every view present (B, N), one (B, N) mask per camera with that camera missing)."""
    full = torch.ones(b, n, dtype=torch.bool, device=device)
    missing_masks = []
    for cam in range(n):
        m = full.clone()
        m[:, cam] = False
        missing_masks.append(m)
    return full, missing_masks


def _time_rounds(
    baseline: MapTRLite,
    safemap: SafeMap,
    images: torch.Tensor,
    masks: tuple[torch.Tensor, list[torch.Tensor]],
    warmup: int,
    repeats: int,
    clock,
    sync,
) -> tuple[dict[tuple[str, str], list[float]], list[float]]:
    """Times of every (model, condition) case per round, round-robin (the order alternating each round, the
    missing camera cycling), and of G-PVR alone on one missing view."""
    full, missing_masks = masks
    n = len(missing_masks)
    times: dict[tuple[str, str], list[float]] = {
        (m, c): [] for m in ("baseline", "safemap") for c in ("full", "missing")
    }
    # A/A control: the baseline timed a second time per round; its ratio to the first is the noise floor
    times[("baseline_again", "full")] = []
    gpvr_times: list[float] = []
    models = {"baseline": baseline, "safemap": safemap, "baseline_again": baseline}
    with torch.inference_mode():
        pv = safemap.extract_pv(images)

        def run(model_name: str, cond: str, r: int) -> None:
            mask = full if cond == "full" else missing_masks[r % n]
            models[model_name](images, mask)
            sync()

        for r in range(warmup):
            for key in times:
                run(*key, r)
            safemap.gpvr(pv, missing_masks[r % n]) if safemap.gpvr is not None else None
        for r in range(repeats):
            order = list(times) if r % 2 == 0 else list(reversed(times))  # alternate who goes first
            for key in order:
                t0 = clock()
                run(*key, r)
                times[key].append(clock() - t0)
            if safemap.gpvr is not None:
                t0 = clock()
                safemap.gpvr(pv, missing_masks[r % n])
                sync()
                gpvr_times.append(clock() - t0)
    return times, gpvr_times


def _summary(
    times: dict[tuple[str, str], list[float]],
    gpvr_times: list[float],
    config: dict,
    n_base: int,
    n_safe: int,
) -> dict:
    """The reported result: medians and minima (ms), their ratios, the A/A control and the parameters."""
    med = {f"{m}/{c}": statistics.median(v) for (m, c), v in times.items()}
    best = {f"{m}/{c}": min(v) for (m, c), v in times.items()}
    return {
        "config": config,
        "median_ms": {k: v * 1e3 for k, v in med.items()},
        "min_ms": {k: v * 1e3 for k, v in best.items()},
        "gpvr_ms": statistics.median(gpvr_times) * 1e3 if gpvr_times else 0.0,
        "ratio": {c: med[f"safemap/{c}"] / med[f"baseline/{c}"] for c in ("full", "missing")},
        "ratio_of_min": {c: best[f"safemap/{c}"] / best[f"baseline/{c}"] for c in ("full", "missing")},
        # the two models timed in the same round on the same view mask: the median of the per-round ratios
        "ratio_paired": {
            c: statistics.median(s / b for s, b in zip(times[("safemap", c)], times[("baseline", c)]))
            for c in ("full", "missing")
        },
        "control_ratio": med["baseline_again/full"] / med["baseline/full"],
        "targets": TARGETS,
        "params": {
            "baseline": n_base,
            "safemap": n_safe,
            "overhead": n_safe - n_base,
            "overhead_pct": 100.0 * (n_safe - n_base) / n_base,
        },
    }


def _print_report(result: dict, args: argparse.Namespace, cameras: int, bev: tuple[int, int]) -> None:
    cfg, med, ratios = result["config"], result["median_ms"], result["ratio"]
    h, w = args.image
    print(
        f"SafeMap vs MapTRLite: {cameras} cameras {h}x{w}, BEV {bev}, batch {cfg['batch']}, "
        f"sampler {args.sampler}, threads {torch.get_num_threads()}, {cfg['repeats']} rounds, "
        f"device {cfg['device']}, {args.clock} clock"
    )
    for c in ("full", "missing"):
        print(
            f"  {c:8s} baseline {med[f'baseline/{c}']:7.1f} ms  safemap "
            f"{med[f'safemap/{c}']:7.1f} ms  "
            f"ratio {ratios[c]:.3f} (target <= {TARGETS[c]}; paired {result['ratio_paired'][c]:.3f}, "
            f"of minima {result['ratio_of_min'][c]:.3f})"
        )
    print(f"  noise floor (baseline / baseline, A/A): {result['control_ratio']:.3f}")
    print(f"  G-PVR alone (one view): {result['gpvr_ms']:.2f} ms")
    p = result["params"]
    print(
        f"  parameters: baseline {p['baseline'] / 1e6:.3f} M, SafeMap {p['safemap'] / 1e6:.3f} M, "
        f"overhead {p['overhead'] / 1e3:.1f} k ({p['overhead_pct']:.1f}%)"
    )


def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    repeats = args.repeats or (8 if args.quick else 30)
    clock = time.perf_counter if args.clock == "wall" else time.process_time
    device = torch.device(args.device)
    torch.manual_seed(0)

    safemap, baseline, gpvr_opts = _models(parser, args, device)
    n_base = sum(p.numel() for p in baseline.parameters())
    n_safe = sum(p.numel() for p in safemap.parameters())
    b, n = args.batch, len(safemap.rig)
    images = torch.rand(b, n, 3, *args.image, device=device)
    masks = _view_masks(b, n, device)
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    times, gpvr_times = _time_rounds(baseline, safemap, images, masks, args.warmup, repeats, clock, sync)

    config = {
        "image": list(args.image),
        "bev": list(safemap.grid.shape),
        "batch": b,
        "gpvr": gpvr_opts,
        "repeats": repeats,
        "threads": torch.get_num_threads(),
        "device": str(device),
        "clock": args.clock,
    }
    result = _summary(times, gpvr_times, config, n_base, n_safe)
    _print_report(result, args, n, safemap.grid.shape)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result, f, indent=2)
    missed = [c for c in ("full", "missing") if result["ratio"][c] > TARGETS[c]]
    if missed:
        print("  target missed: " + ", ".join(missed))
    return 1 if (args.check and missed) else 0


if __name__ == "__main__":
    sys.exit(main())
