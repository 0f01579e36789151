"""What ``eval.gpvr_swap=oracle_covered`` fills with the truth: per camera, the share of a missing camera's
PV feature pixels whose ground point another camera sees (no model, no data).

For the rig at the given image size and PV stride, every feature pixel's ray is cut with the ground within
``--max-range`` (:func:`safemap_geo.geometry.ground_points`); a ground pixel is covered when any other camera
sees its point (:func:`safemap_geo.geometry.ground_covisibility`, all other cameras available). Prints a
table per camera and the time of one covisibility computation.

    python benchmarks/feature_covisibility.py [--rig nuscenes] [--image-size 128 352] [--stride 16]
"""

from __future__ import annotations

import argparse
import time

from safemap_geo.geometry import CameraRig, ground_covisibility, ground_points


def shares(rig: CameraRig, stride: int, max_range: float) -> dict[str, dict[str, float]]:
    """``{camera: {"ground", "covered", "covered_of_ground"}}``: shares of the camera's feature pixels."""
    h, w = (-(-s // stride) for s in rig.image_size)
    _, hits = ground_points(rig, (h, w), stride, max_range)
    covered = ground_covisibility(rig, (h, w), stride, max_range).any(dim=1)  # every other camera available
    out = {}
    for m, cam in enumerate(rig.names):
        ground = float(hits[m].double().mean())
        cov = float(covered[m].double().mean())
        out[cam] = {"ground": ground, "covered": cov, "covered_of_ground": cov / ground if ground else 0.0}
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rig", default="nuscenes")
    parser.add_argument("--image-size", type=int, nargs=2, default=(128, 352))
    parser.add_argument("--stride", type=int, default=16)
    parser.add_argument("--max-range", type=float, default=60.0)
    args = parser.parse_args(argv)
    rig = CameraRig.preset(args.rig, tuple(args.image_size))
    start = time.perf_counter()
    table = shares(rig, args.stride, args.max_range)
    seconds = time.perf_counter() - start
    h, w = (-(-s // args.stride) for s in rig.image_size)
    print(
        f"{args.rig} {args.image_size[0]}x{args.image_size[1]}, stride {args.stride} ({h}x{w} features), "
        f"ground within {args.max_range:g} m"
    )
    print("| camera | ground pixels % | covered % | covered % of ground |")
    print("|---|---:|---:|---:|")
    for cam, s in table.items():
        cells = (100 * s["ground"], 100 * s["covered"], 100 * s["covered_of_ground"])
        print(f"| {cam} | " + " | ".join(f"{c:.1f}" for c in cells) + " |")
    print(f"shares and covisibility computed in {seconds * 1e3:.1f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
