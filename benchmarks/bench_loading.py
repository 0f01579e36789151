"""Benchmark of real-format loading: nuScenes key frames at 128 x 352 from 1600 x 900 JPEGs, samples/s.

A nuScenes root is exported from SynthRoad (``data.real.export_nuscenes``, 1600 x 900 JPEGs, 6 cameras) into a
temporary folder; the loader (:class:`~safemap_geo.data.real.nuscenes.NuScenes`, index built once) then reads
every sample ``--passes`` times in one process with one OpenCV thread (what one DataLoader worker does).
Arms, interleaved per pass: the loader (OpenCV reduced decoding, ``IMREAD_REDUCED_COLOR_4`` here, then
``INTER_AREA``) and, for reference, full-size decoding + resize of the same files. Target: loader >= 30
samples/s per process, from the process's CPU time (one core's rate; steadier than wall time on a
shared machine; exit 1 when missed).

    python benchmarks/bench_loading.py [--quick] [--samples 3] [--passes 4] [--sensor-noise 1.0]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import cv2

from safemap_geo.data import SynthRoad
from safemap_geo.data.real.export_nuscenes import export_nuscenes
from safemap_geo.data.real.nuscenes import NuScenes

TARGET = 30.0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer passes")
    parser.add_argument("--samples", type=int, default=3, help="exported key frames (1600 x 900, 6 cameras)")
    parser.add_argument("--passes", type=int, default=4)
    parser.add_argument(
        "--sensor-noise",
        type=float,
        default=1.0,
        help="SynthRoad's sensor noise (1 = default); noise makes larger JPEGs, whose entropy "
        "decoding dominates",
    )
    args = parser.parse_args(argv)
    cv2.setNumThreads(1)
    passes = 2 if args.quick else args.passes
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "nuscenes"
        t0 = time.perf_counter()
        export_nuscenes(
            root,
            {
                "val": SynthRoad(
                    "val", args.samples, seed=0, image_size=(900, 1600), sensor_noise=args.sensor_noise
                )
            },
            version="v1.0-trainval",
        )
        t_export = time.perf_counter() - t0
        t0 = time.perf_counter()
        ds = NuScenes(root, "val", "v1.0-trainval", image_size=(128, 352), cache_dir=Path(tmp) / "cache")
        t_index = time.perf_counter() - t0
        files = [root / c["file"] for rec in ds.samples for c in rec["cameras"]]
        kb = sum(f.stat().st_size for f in files) / len(files) / 1024

        def loader() -> None:
            for i in range(len(ds)):
                ds[i]

        def full() -> None:
            for f in files:
                cv2.resize(cv2.imread(str(f)), (352, 128), interpolation=cv2.INTER_AREA)

        names = ("loader (reduced decoding)", "full decode + resize")
        times: dict[str, list[float]] = {k: [] for k in names}
        cpu: dict[str, list[float]] = {k: [] for k in names}
        loader()  # warm the page cache
        for _ in range(passes):
            for name, fn in zip(names, (loader, full)):
                c0, p0 = time.perf_counter(), time.process_time()
                fn()
                cpu[name].append(time.process_time() - p0)
                times[name].append(time.perf_counter() - c0)
    n = len(ds)
    print(
        f"nuScenes-format loading: {n} key frames x 6 cameras, 1600x900 JPEGs -> 128x352, 1 process, "
        f"1 OpenCV thread, {passes} interleaved passes (best pass)"
    )
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"  export {t_export:.1f} s, index build {t_index:.2f} s, mean JPEG {kb:.0f} KB, "
        f"load average {load:.1f} on {os.cpu_count()} CPUs"
    )
    rates = {}
    print(f"  {'':26s} {'CPU time':>14s} {'wall time':>14s}")
    for name, ts in times.items():
        rates[name] = n / min(cpu[name])
        print(f"  {name:26s} {rates[name]:7.1f} samples/s {n / min(ts):7.1f} samples/s")
    speedup = rates["loader (reduced decoding)"] / rates["full decode + resize"]
    print(
        f"  reduced / full decoding (CPU): {speedup:.2f}x; target loader >= {TARGET:.0f} samples/s of "
        "process CPU "
        f"(one core; the wall rate drops with the machine's load)"
    )
    if rates["loader (reduced decoding)"] < TARGET:
        print("  MISSED: the loader reads fewer than 30 samples/s")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
