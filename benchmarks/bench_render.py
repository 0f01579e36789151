"""Benchmark: SynthRoad rendering throughput in one process (scene + GT + 6 cameras + float tensor).

Default: the nuScenes rig at 192 x 352, 6 cameras, ``SynthRoad("train", N)[i]`` for N samples after a warm-up
(the process-wide textures and the per-rig maps are built once). One OpenCV and one torch thread, as in a
DataLoader worker. Prints samples/s from wall time and from process CPU time (steadier on a shared machine),
and a per-stage breakdown (scene generation, GT extraction, ground raster, cameras; and the cameras again with
the depth targets, which items carry). The samples are timed
in 4 blocks (the same samples each time); the target is checked on the fastest block's CPU-time rate, which
is the least disturbed by other processes on a shared machine.

    python benchmarks/bench_render.py [--quick] [--samples N] [--image-size H W] [--rig nuscenes|argoverse2]

Exit status: 1 when the best block's CPU-time rate is below the target (50 samples/s; full run only).
"""

from __future__ import annotations

import argparse
import sys
import time

TARGET = 50.0


def _stages(ds, indices) -> dict[str, float]:
    """Process CPU seconds per stage over ``indices``."""
    from safemap_geo.data.depth_targets import DEPTH_STRIDE
    from safemap_geo.data.synthroad.gt import extract_gt

    out = {"scene": 0.0, "gt": 0.0, "raster": 0.0, "cameras": 0.0, "cameras+depth": 0.0}
    r = ds.renderer
    for i in indices:
        t0 = time.process_time()
        sc = ds.scene(i)
        t1 = time.process_time()
        extract_gt(sc, ds.window)
        t2 = time.process_time()
        raster = r.ground_raster(sc)
        t3 = time.process_time()
        r.render(sc, raster)
        t4 = time.process_time()
        r.render_views(sc, raster, DEPTH_STRIDE)
        out["cameras+depth"] += time.process_time() - t4
        out["scene"] += t1 - t0
        out["gt"] += t2 - t1
        out["raster"] += t3 - t2
        out["cameras"] += t4 - t3
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="40 samples, no target check")
    parser.add_argument("--samples", type=int, default=200)
    parser.add_argument("--image-size", type=int, nargs=2, default=(192, 352), metavar=("H", "W"))
    parser.add_argument("--rig", default="nuscenes")
    parser.add_argument("--no-occluders", action="store_true")
    args = parser.parse_args(argv)

    import cv2
    import torch

    cv2.setNumThreads(1)
    torch.set_num_threads(1)
    from safemap_geo.data import SynthRoad

    n = 40 if args.quick else int(args.samples)
    ds = SynthRoad(
        "train", n + 5, rig=args.rig, image_size=tuple(args.image_size), occluders=not args.no_occluders
    )
    for i in range(n, n + 5):  # warm-up: textures, per-rig maps, haze levels
        ds[i]
    blocks = 4
    size = max(1, n // blocks)
    walls, cpus = [], []
    for _ in range(blocks):  # the same samples in every block, so blocks differ only by machine noise
        w0, c0 = time.perf_counter(), time.process_time()
        for i in range(size):
            ds[i]
        walls.append(time.perf_counter() - w0)
        cpus.append(time.process_time() - c0)
    wall, cpu = sum(walls), sum(cpus)
    best = size / min(cpus)
    stages = _stages(ds, range(min(n, 40)))
    per = 1e3 / min(n, 40)
    h, w = ds.image_size
    print(f"bench_render: {len(ds.rig)} cameras {h}x{w}, {n} samples, one process (1 OpenCV / torch thread)")
    total = size * blocks
    print(f"  wall: {total / wall:7.1f} samples/s ({1e3 * wall / total:.1f} ms/sample)")
    print(
        f"  cpu:  {total / cpu:7.1f} samples/s ({1e3 * cpu / total:.1f} ms/sample), best of {blocks} "
        "blocks of"
        f" {size}: {best:.1f} samples/s   target >= {TARGET:.0f}"
    )
    print("  stages (ms/sample, cpu): " + ", ".join(f"{k} {v * per:.1f}" for k, v in stages.items()))
    if args.quick:
        return 0
    ok = best >= TARGET
    print("  target met" if ok else "  TARGET MISSED")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
