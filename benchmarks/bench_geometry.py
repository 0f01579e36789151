"""Benchmark of BEV lifting: cached sampling grids versus recomputing the projection on every call.

Default sizes (the project's model): nuScenes rig at 192 x 352 images, 6 cameras, 64-channel feature maps of
stride 16 (12 x 22), 100 x 50 BEV (0.6 m), one pillar height, batch 4. Prints ms per batch for

- ``cached``: :func:`lift_to_bev` with its grid cache (steady state),
- ``module``: :class:`BevLifter` (grid as a buffer, input checks on),
- ``recompute``: :func:`lift_to_bev` with ``use_cache=False`` (projection every call),
- ``dense reference``: :func:`lift_with_grid` on a precomputed dense grid (every camera sampled at every
  cell),
- ``cached fwd+bwd``: the cached lift with a backward pass to the features (what training pays),

and the ratio recompute / cached (from process CPU time, steadier than wall time on a shared machine). Exits
non-zero when the cache is not faster (ratio < 1).

    python benchmarks/bench_geometry.py [--quick] [--batch 4] [--channels 64] [--heights 0.0 ...]
                                        [--threads 1]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Callable

import torch

from safemap_geo.geometry import (
    BevGrid,
    BevLifter,
    CameraRig,
    bev_sampling_grid,
    clear_lift_cache,
    lift_to_bev,
    lift_with_grid,
)


def _time_ms(fn: Callable[[], object], reps: int, warmup: int = 2) -> tuple[float, float]:
    """``(median wall ms, min process-CPU ms)`` of ``fn`` over ``reps`` runs after ``warmup`` runs.

    On a shared machine the CPU time of this process (with one thread) is far steadier than wall time; the
    ratio is taken from it.
    """
    for _ in range(warmup):
        fn()
    wall, cpu = [], []
    for _ in range(reps):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        cpu.append((time.process_time() - c0) * 1e3)
        wall.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(wall), min(cpu)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repetitions")
    parser.add_argument("--batch", type=int, default=4)
    parser.add_argument("--channels", type=int, default=64)
    parser.add_argument("--image", type=int, nargs=2, default=(192, 352), metavar=("H", "W"))
    parser.add_argument("--stride", type=int, default=16)
    parser.add_argument("--resolution", type=float, default=0.6)
    parser.add_argument("--heights", type=float, nargs="+", default=(0.0,))
    parser.add_argument(
        "--threads", type=int, default=1, help="torch.set_num_threads (default 1: steady timings)"
    )
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    reps = 5 if args.quick else 20

    h_img, w_img = args.image
    rig = CameraRig.nuscenes((h_img, w_img)).to(dtype=torch.float32)
    grid = BevGrid(resolution=args.resolution)
    h, w = h_img // args.stride, w_img // args.stride
    feats = torch.randn(args.batch, len(rig), args.channels, h, w)
    mask = torch.ones(args.batch, len(rig), dtype=torch.bool)
    mask[0, 0] = False
    heights = tuple(args.heights)
    lifter = BevLifter(rig, grid, heights)

    clear_lift_cache()
    with torch.no_grad():
        t_cached = _time_ms(lambda: lift_to_bev(feats, rig, grid, heights, mask), reps)
        t_module = _time_ms(lambda: lifter(feats, mask), reps)
        t_recompute = _time_ms(lambda: lift_to_bev(feats, rig, grid, heights, mask, use_cache=False), reps)
        dense = bev_sampling_grid(rig, grid, heights, dtype=feats.dtype)
        t_dense = _time_ms(lambda: lift_with_grid(feats, *dense, mask), reps)
    feats_g = feats.clone().requires_grad_(True)

    def fwd_bwd() -> None:
        bev, _ = lift_to_bev(feats_g, rig, grid, heights, mask)
        bev.sum().backward()

    t_train = _time_ms(fwd_bwd, reps)
    ratio = t_recompute[1] / t_cached[1]

    hb, wb = grid.shape
    print(
        f"lift_to_bev: batch {args.batch}, {len(rig)} cameras, {args.channels} ch, features {h}x{w} "
        f"(image {h_img}x{w_img}, stride {args.stride}), BEV {hb}x{wb}, heights {heights}, "
        f"threads {torch.get_num_threads()}, {reps} runs"
    )
    print(f"  {'':16s} {'wall (median)':>14s} {'CPU (min)':>11s}")
    for label, (wall, cpu) in (
        ("cached", t_cached),
        ("module", t_module),
        ("recompute", t_recompute),
        ("dense reference", t_dense),
        ("cached fwd+bwd", t_train),
    ):
        print(f"  {label:16s} {wall:11.2f} ms {cpu:8.2f} ms  per batch")
    print(f"  ratio recompute / cached (CPU) = {ratio:.2f}x")
    if ratio < 1.0:
        print("  MISSED: the cached lift is not faster than recomputing the projection")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
