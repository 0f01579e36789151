"""Benchmark: the training-step cost of depth supervision and of the depth-weighted lift, side by side.

Three variants of the demo network (MapTRLite defaults with the BEV segmentation head, 128 x 352 images,
50 x 25 BEV, batch 4) train on the same SynthRoad batches (rendered once, with their depth targets):

- ``baseline``: the demo recipe (``criterion.weight_seg=1``);
- ``depth``: plus ``model.depth_bins`` and ``criterion.weight_depth=3``;
- ``depth_lift``: plus ``model.depth_lift=true``.

Each round runs ``--steps`` steps of every variant in turn (so drift on a shared machine hits all alike); the
first round is a warm-up. Steps are timed in process CPU time (steadier than wall time on a shared machine)
with ``--threads`` torch threads (default 1). Prints the median and best CPU seconds per step of each variant
and the ratios to the baseline, and writes them as JSON with ``--out``.

    python benchmarks/bench_depth.py [--rounds 3] [--steps 4] [--bins 60] [--threads 1] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import torch


def _variants(bins: int) -> dict[str, tuple[dict, dict]]:
    seg = {"bev_seg": True}
    return {
        "baseline": (seg, {"weight_seg": 1.0}),
        "depth": ({**seg, "depth_bins": bins}, {"weight_seg": 1.0, "weight_depth": 3.0}),
        "depth_lift": (
            {**seg, "depth_bins": bins, "depth_lift": True},
            {"weight_seg": 1.0, "weight_depth": 3.0},
        ),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--steps", type=int, default=4)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--bins", type=int, default=60)
    parser.add_argument("--batch", type=int, default=4)
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)

    torch.set_num_threads(args.threads)
    from safemap_geo.data import SynthRoad
    from safemap_geo.data.batching import collate_samples
    from safemap_geo.geometry import BevGrid
    from safemap_geo.models import MapCriterion, MapTRLite, build_targets

    ds = SynthRoad("train", args.batch * 2, seed=0)
    grid = BevGrid()
    batches = [collate_samples([ds[i] for i in range(k, k + args.batch)]) for k in (0, args.batch)]
    runs = {}
    for name, (model_args, crit_args) in _variants(args.bins).items():
        torch.manual_seed(0)
        model = MapTRLite(ds.rig, grid, **model_args).train()
        crit = MapCriterion(grid=grid, **crit_args)
        opt = torch.optim.AdamW(model.parameters(), lr=1e-4)
        runs[name] = (model, crit, opt)
    targets = []
    for batch in batches:
        t = build_targets(batch["gt_pts"], batch["gt_labels"], grid, 20, num_classes=3)
        for ti, d in zip(t, batch["depth"]):
            ti["depth"] = d
        targets.append(t)
    times: dict[str, list[float]] = {name: [] for name in runs}
    for r in range(args.rounds):
        for name, (model, crit, opt) in runs.items():
            for s in range(args.steps):
                k = s % len(batches)
                t0 = time.process_time()
                loss = crit(model(batches[k]["images"], batches[k]["view_mask"]), targets[k])["loss"]
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                if r > 0:
                    times[name].append(time.process_time() - t0)
    base = statistics.median(times["baseline"])
    result = {}
    print(
        f"bench_depth: batch {args.batch}, {args.rounds - 1} timed rounds x {args.steps} steps, "
        f"{args.bins} bins, {args.threads} thread(s), CPU seconds"
    )
    for name, ts in times.items():
        med, best = statistics.median(ts), min(ts)
        result[name] = {"median_s": med, "best_s": best, "ratio_median": med / base}
        print(f"  {name:<11} median {med:.3f} s/step, best {best:.3f} s/step, x{med / base:.3f} of baseline")
    if args.out:
        with open(args.out, "w") as f:
            json.dump(result, f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
