"""Benchmark of MapTRLite training: forward + matching/loss + backward + AdamW step, samples per second.

Default configuration (the project's training default, conf/train.yaml): nuScenes rig at 128 x 352 images,
6 cameras, 50 x 25 BEV (1.2 m cells; ``--resolution 0.6`` for the 100 x 50 BEV of experiment=reference), 50 x
20 queries, batch 4, random images and a few random GT
polylines per sample (one closed ring). Prints the parameter count, the median and best time per step with
samples/s, the process CPU time per step, and a per-stage breakdown of the forward pass; exits non-zero when
the median training rate is below ``--target`` samples/s. On a shared machine the best step is the fairer
number (other processes inflate the median; oversubscribed OpenMP threads inflate it a lot).

    python benchmarks/bench_model.py [--quick] [--batch 4] [--image H W] [--resolution 1.2] [--threads N]
        [--model-args '{"bev_blocks": 0}'] [--compile]

``--compile`` times the same steps with the backbone, neck, BEV encoder and decoder under ``torch.compile``
(inductor); the warm-up steps, which compile, are timed apart, and the forward breakdown is skipped.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from dataclasses import dataclass

import numpy as np
import torch

from safemap_geo.geometry import BevGrid, CameraRig
from safemap_geo.models import MapCriterion, MapTRLite, build_targets

CLIP_NORM = 35.0  # the gradient norm clip of training (conf/trainer/cpu.yaml)


def _random_gt(rng: np.random.Generator, batch: int) -> tuple[list[list[np.ndarray]], list[torch.Tensor]]:
    """Per sample: 4 random lines (dividers / boundaries) and one closed crossing ring, metres."""
    gt_pts, gt_labels = [], []
    for _ in range(batch):
        polys, labels = [], []
        for k in range(4):
            y = rng.uniform(-12, 12)
            xs = np.linspace(-28, 28, 6)
            polys.append(np.stack([xs, y + rng.normal(0, 0.5, 6)], 1))
            labels.append(0 if k < 2 else 2)
        x0, y0 = rng.uniform(-20, 20), rng.uniform(-8, 8)
        polys.append(np.array([[x0, y0], [x0 + 3, y0], [x0 + 3, y0 + 6], [x0, y0 + 6], [x0, y0]]))
        labels.append(1)
        gt_pts.append(polys)
        gt_labels.append(torch.tensor(labels))
    return gt_pts, gt_labels


@dataclass
class TrainSetup:
    """The benchmark's training objects: model (train mode), criterion, AdamW, a random batch and its GT."""

    rig: CameraRig
    grid: BevGrid
    model: MapTRLite
    criterion: MapCriterion
    optim: torch.optim.Optimizer
    images: torch.Tensor  # (B, N, 3, H, W) in [0, 1]
    gt_pts: list[list[np.ndarray]]
    gt_labels: list[torch.Tensor]

    def targets(self) -> list[dict[str, torch.Tensor]]:
        """The batch's matching targets (built every step, as training does)."""
        return build_targets(self.gt_pts, self.gt_labels, self.grid, self.model.num_pts)


def build_training(
    batch: int,
    image: tuple[int, int],
    resolution: float,
    model_args: dict | None = None,
    fused: bool = False,
) -> TrainSetup:
    """The nuScenes rig at ``image`` (H, W), a BEV grid of ``resolution`` m, MapTRLite(**model_args), the
    criterion, AdamW (lr 6e-4, weight decay 0.01; one fused kernel with ``fused``, as conf/train.yaml), random
    images (batch, 6, 3, H, W) and random GT (seeded)."""
    rig = CameraRig.nuscenes(tuple(image)).to(dtype=torch.float32)
    grid = BevGrid(resolution=resolution)
    model = MapTRLite(rig, grid, **(model_args or {})).train()
    optim = torch.optim.AdamW(model.parameters(), lr=6e-4, weight_decay=0.01, fused=fused)
    images = torch.rand(batch, len(rig), 3, *image)
    gt_pts, gt_labels = _random_gt(np.random.default_rng(0), batch)
    return TrainSetup(rig, grid, model, MapCriterion(grid=grid), optim, images, gt_pts, gt_labels)


def train_step(setup: TrainSetup) -> float:
    """One training step (forward, matching and loss, backward, gradient clipping at 35, AdamW); the loss."""
    losses = setup.criterion(setup.model(setup.images), setup.targets())
    setup.optim.zero_grad(set_to_none=True)
    losses["loss"].backward()
    torch.nn.utils.clip_grad_norm_(setup.model.parameters(), CLIP_NORM)
    setup.optim.step()
    return float(losses["loss"].detach())


@torch.no_grad()
def _forward_breakdown(model: MapTRLite, images: torch.Tensor) -> dict[str, float]:
    """Seconds of each forward stage without autograd."""
    stages = {}
    t0 = time.perf_counter()
    pv = model.extract_pv(images)
    stages["extract_pv"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    bev = model.pv_to_bev(pv)
    stages["pv_to_bev"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    model.decode(bev)
    stages["decode"] = time.perf_counter() - t0
    return stages


def add_training_arguments(parser: argparse.ArgumentParser) -> None:
    """The training step's options: --batch, --image H W, --resolution, --steps, --threads, --model-args."""
    parser.add_argument("--batch", type=int, default=4)
    parser.add_argument("--image", type=int, nargs=2, default=(128, 352), metavar=("H", "W"))
    parser.add_argument("--resolution", type=float, default=1.2)
    parser.add_argument("--steps", type=int, default=None, help="timed steps (default 10, 3 with --quick)")
    parser.add_argument("--threads", type=int, default=None, help="torch.set_num_threads (default: torch's)")
    parser.add_argument("--model-args", default="{}", help="JSON dict of extra MapTRLite arguments")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer steps")
    add_training_arguments(parser)
    parser.add_argument("--target", type=float, default=10.0, help="samples/s below which the exit code is 1")
    parser.add_argument("--compile", action="store_true", help="torch.compile the network's four parts")
    args = parser.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    steps = args.steps or (3 if args.quick else 10)

    setup = build_training(args.batch, tuple(args.image), args.resolution, json.loads(args.model_args))
    model, grid, rig, images = setup.model, setup.grid, setup.rig, setup.images
    n_params = sum(p.numel() for p in model.parameters())

    if args.compile:
        for name in ("backbone", "neck", "bev_encoder", "decoder"):
            setattr(model, name, torch.compile(getattr(model, name)))
    t0 = time.perf_counter()
    for _ in range(2):
        train_step(setup)
    warmup = time.perf_counter() - t0
    times, cpu = [], []
    for _ in range(steps):
        t0, c0 = time.perf_counter(), time.process_time()
        train_step(setup)
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    t_step, t_best = statistics.median(times), min(times)
    rate = args.batch / t_step

    # forward breakdown (no grad): where the time goes (skipped when compiled: it would compile again)
    stages = {} if args.compile else _forward_breakdown(model, images)

    h, w = args.image
    print(
        f"MapTRLite: {n_params / 1e6:.2f} M parameters; {len(rig)} cameras {h}x{w}, BEV {grid.shape}, "
        f"queries {model.num_vec}x{model.num_pts}, batch {args.batch}, threads {torch.get_num_threads()}"
    )
    if args.compile:
        print(f"torch.compile: the 2 warm-up steps (compilation included) took {warmup:.1f} s")
    else:
        print("forward (no grad) ms: " + ", ".join(f"{k} {v * 1e3:.0f}" for k, v in stages.items()))
    print(
        f"train step: {t_step * 1e3:.0f} ms median of {steps} -> {rate:.2f} samples/s (target "
        f"{args.target}); "
        f"best {t_best * 1e3:.0f} ms -> {args.batch / t_best:.2f} samples/s; "
        f"CPU time {statistics.median(cpu) * 1e3:.0f} ms per step"
    )
    return 0 if rate >= args.target else 1


if __name__ == "__main__":
    sys.exit(main())
