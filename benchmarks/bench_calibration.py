"""Benchmark of per-sample calibration: a batch in the rig's own calibration versus 4 distinct calibrations.

The model of ``conf/model/maptr_lite.yaml`` (nuScenes rig, 128 x 352 images, 50 x 25 BEV), batch 4, one
thread. Rounds interleave the arms so machine load hits all of them alike; per arm the minimum process-CPU
time over rounds. Arms:

- ``no calibration``: ``model(images)`` (the construction rig);
- ``rig calibration``: ``model(images, intrinsics, ego_T_cam)`` with the rig's own values (what SynthRoad
  batches pass): must cost the same as ``no calibration`` (target: ratio <= 1.10, else exit 1);
- ``4 calibrations``: every sample its own rig (turned 1-4 degrees, focal x 0.97-1.03), warm caches (per
  calibration, the lifting is one sparse product per group);
- ``first use``: building the geometry of 4 new calibrations (once per calibration, then cached).

Forward in eval mode and forward + backward in training mode.

    python benchmarks/bench_calibration.py [--quick] [--batch 4]
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import torch

from safemap_geo.geometry import BevGrid, CameraRig
from safemap_geo.models import MapTRLite


def _turned(rig: CameraRig, yaw_deg: float, focal: float) -> CameraRig:
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    turn = torch.eye(4, dtype=torch.float64)
    turn[:2, :2] = torch.tensor([[c, -s], [s, c]], dtype=torch.float64)
    K = rig.intrinsics.double().clone()
    K[:, :2, :2] *= focal
    return CameraRig(rig.names, K, turn @ rig.ego_T_cam.double(), rig.image_size)


def _cpu_ms(fn) -> float:
    c0 = time.process_time()
    fn()
    return (time.process_time() - c0) * 1e3


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer rounds")
    parser.add_argument("--batch", type=int, default=4)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    torch.manual_seed(0)
    rounds = 3 if args.quick else 8
    b = args.batch
    rig = CameraRig.nuscenes((128, 352))
    grid = BevGrid((-30.0, 30.0), (-15.0, 15.0), 1.2)
    model = MapTRLite(rig, grid)
    images = torch.rand(b, len(rig), 3, 128, 352)
    own_K = rig.intrinsics.float()[None].expand(b, -1, -1, -1).contiguous()
    own_T = rig.ego_T_cam.float()[None].expand(b, -1, -1, -1).contiguous()
    rigs = [_turned(rig, 1.0 + k, 0.97 + 0.02 * k) for k in range(b)]
    mix_K = torch.stack([r.intrinsics.float() for r in rigs])
    mix_T = torch.stack([r.ego_T_cam.float() for r in rigs])
    arms = {
        "no calibration": {},
        "rig calibration": {"intrinsics": own_K, "ego_T_cam": own_T},
        f"{b} calibrations": {"intrinsics": mix_K, "ego_T_cam": mix_T},
    }

    def infer(kw):
        with torch.no_grad():
            model(images, **kw)

    def train(kw):
        out = model(images, **kw)
        (out["pred_points"].sum() + out["pred_logits"].sum()).backward()

    model.eval()
    fresh = [_turned(rig, -1.0 - k, 1.01) for k in range(b)]
    first = _cpu_ms(
        lambda: infer(
            {
                "intrinsics": torch.stack([r.intrinsics.float() for r in fresh]),
                "ego_T_cam": torch.stack([r.ego_T_cam.float() for r in fresh]),
            }
        )
    )
    results = {}
    for mode, fn, train_mode in (("forward", infer, False), ("fwd+bwd", train, True)):
        model.train(train_mode)
        for kw in arms.values():
            fn(kw)  # warm-up (and the geometry of the 4 calibrations)
        times: dict[str, list[float]] = {k: [] for k in arms}
        for _ in range(rounds):
            for name, kw in arms.items():
                times[name].append(_cpu_ms(lambda kw=kw, fn=fn: fn(kw)))
        results[mode] = {k: min(v) for k, v in times.items()}
    print(
        f"per-sample calibration: MapTRLite (maptr_lite), nuScenes rig 128x352, BEV {grid.shape}, batch {b}, "
        f"1 thread, {rounds} interleaved rounds (min process-CPU ms per batch)"
    )
    print(f"  {'':18s} {'forward':>10s} {'fwd+bwd':>10s}")
    for name in arms:
        print(f"  {name:18s} {results['forward'][name]:8.1f} ms {results['fwd+bwd'][name]:8.1f} ms")
    base = results["forward"]["no calibration"]
    own = results["forward"]["rig calibration"] / base
    mixed = results["forward"][f"{b} calibrations"] / base
    own_t = results["fwd+bwd"]["rig calibration"] / results["fwd+bwd"]["no calibration"]
    mixed_t = results["fwd+bwd"][f"{b} calibrations"] / results["fwd+bwd"]["no calibration"]
    print(f"  ratio rig calibration / none: forward {own:.3f}, fwd+bwd {own_t:.3f} (target <= 1.10)")
    print(f"  ratio {b} calibrations / none: forward {mixed:.3f}, fwd+bwd {mixed_t:.3f}")
    print(f"  first use of {b} new calibrations (geometry built, then cached): {first:.1f} ms forward")
    if max(own, own_t) > 1.10:
        print("  MISSED: a batch in the rig's own calibration is slower than one without calibration")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
