"""Benchmark of the perspective-view segmentation loss at the demo configuration: what its targets cost per
batch and the training step with it against without, in one process.

    python benchmarks/bench_pv_seg.py [--steps 30] [--blocks 3] [--threads N]

The demo config (``conf/``, ``experiment=demo``) is composed twice, as it is and with ``model.pv_seg=true
criterion.weight_pv_seg=2.0``; both Lightning modules are built from the same seed and trained on the same
fixed SynthRoad training batches (rendered once): one step is ``MapLitModule.training_step`` (view masking,
forward, targets, losses) + backward + the AdamW step. The two run in alternating blocks of ``--steps``
steps (A B A B ...), so that a slower spell of a shared machine hits both. Prints JSON: the median seconds
of ``build_pv_targets`` per batch, the median step of each recipe and their ratio.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
import warnings
from pathlib import Path

import torch

PV_SEG = ["model.pv_seg=true", "criterion.weight_pv_seg=2.0"]


def _config(overrides: list[str], cache: str):
    from hydra import compose, initialize_config_dir

    conf = Path(__file__).resolve().parents[1] / "conf"
    with initialize_config_dir(config_dir=str(conf), version_base="1.3"):
        return compose("train", overrides=["experiment=demo", f"paths.cache_dir={cache}", *overrides])


def _batches(cfg, count: int) -> list[dict]:
    from hydra.utils import instantiate

    dm = instantiate(cfg.data)
    dm.setup("fit")
    loader = iter(dm.train_dataloader())
    return [next(loader) for _ in range(count)]


def _module(cfg):
    from safemap_geo.lit.builders import build_lit_module

    torch.manual_seed(0)
    lit = build_lit_module(cfg, save_config=False)
    lit.train()
    optimizer = lit.configure_optimizers()
    return lit, optimizer["optimizer"] if isinstance(optimizer, dict) else optimizer


def _steps(lit, optimizer, batches: list[dict], steps: int) -> list[float]:
    times = []
    for i in range(steps):
        batch = batches[i % len(batches)]
        t0 = time.perf_counter()
        optimizer.zero_grad(set_to_none=True)
        loss = lit.training_step(batch, i)
        loss.backward()
        optimizer.step()
        times.append(time.perf_counter() - t0)
    return times


def _target_seconds(cfg, batches: list[dict], repeats: int) -> float:
    from safemap_geo.models.pv_targets import build_pv_targets
    from safemap_geo.models.safemap import pv_feature_size

    h, w = batches[0]["images"].shape[-2:]
    size = pv_feature_size((h, w), int(cfg.model.pv_stride))
    times = []
    for i in range(repeats):
        b = batches[i % len(batches)]
        t0 = time.perf_counter()
        build_pv_targets(b["gt_pts"], b["gt_labels"], b["intrinsics"], b["ego_T_cam"], (h, w), size)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=30, help="steps per block")
    parser.add_argument("--blocks", type=int, default=3, help="blocks of each recipe, alternating")
    parser.add_argument("--batches", type=int, default=2, help="fixed training batches (rendered once)")
    parser.add_argument("--threads", type=int, default=None)
    args = parser.parse_args(argv)
    warnings.filterwarnings("ignore", message=".*self.log.*")  # the steps run without a Trainer
    if args.threads:
        torch.set_num_threads(args.threads)
    with tempfile.TemporaryDirectory(prefix="bench-pv-seg-") as cache:
        base_cfg, pv_cfg = _config([], cache), _config(PV_SEG, cache)
        batches = _batches(base_cfg, args.batches)
        recipes = {"baseline": _module(base_cfg), "pv_seg": _module(pv_cfg)}
        for lit, opt in recipes.values():
            _steps(lit, opt, batches, 3)  # warm-up
        times: dict[str, list[float]] = {name: [] for name in recipes}
        for _ in range(args.blocks):
            for name, (lit, opt) in recipes.items():
                times[name] += _steps(lit, opt, batches, args.steps)
        result = {
            "batch": int(batches[0]["images"].shape[0]),
            "image_size": list(batches[0]["images"].shape[-2:]),
            "threads": torch.get_num_threads(),
            "steps_each": args.steps * args.blocks,
            "pv_targets_s_per_batch": _target_seconds(pv_cfg, batches, 20),
            "step_s_median": {k: statistics.median(v) for k, v in times.items()},
            "step_s_best": {k: min(v) for k, v in times.items()},
        }
    med = result["step_s_median"]
    result["step_ratio_median"] = med["pv_seg"] / med["baseline"]
    print(json.dumps(result, indent=1))
    return result


if __name__ == "__main__":
    main()
