"""How much of a missing camera's wedge another camera sees, now and in an earlier key frame (no model).

For SynthRoad sequence scenes of one split, every GT instance is assigned to a wedge group
(:func:`safemap_geo.lit.wedge.wedge_groups`) for every camera taken as persistently missing, once with the
current frame only and once with the key frame ``--lookback`` frames back (``dt`` apart): the count of
``mostly-covered`` instances is the most any temporal reconstruction can draw on. Prints a table per camera.

    python benchmarks/wedge_coverage.py [--scenes 20] [--split test] [--lookback 1] [--dt 0.5]
"""

from __future__ import annotations

import argparse
import collections

import numpy as np

from safemap_geo.data.synthroad.gt import extract_gt
from safemap_geo.data.synthroad.sequence import SynthRoadSequence, pose_matrix
from safemap_geo.lit.wedge import GROUPS, wedge_groups


def coverage(scenes: int, split: str, lookback: int, dt: float) -> dict[str, dict[str, collections.Counter]]:
    """``{"now" | "with previous": {camera: Counter(group -> instances)}}``."""
    ds = SynthRoadSequence(split, scenes, frames=lookback, dt=dt)
    rig = ds.rig
    out = {
        "now": collections.defaultdict(collections.Counter),
        "with previous": collections.defaultdict(collections.Counter),
    }
    for i in range(scenes):
        sc = ds.scene(i)
        pts, _ = extract_gt(sc, ds.window)
        pose = np.linalg.inv(pose_matrix(*ds.previous_poses(i, sc)[-1]))
        for m, cam in enumerate(rig.names):
            avail = [j != m for j in range(len(rig))]
            out["now"][cam].update(wedge_groups(pts, rig, m))
            out["with previous"][cam].update(wedge_groups(pts, rig, m, pose, avail))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=20)
    parser.add_argument("--split", default="test")
    parser.add_argument("--lookback", type=int, default=1, help="key frames back (1 = t-1)")
    parser.add_argument("--dt", type=float, default=0.5)
    args = parser.parse_args(argv)
    result = coverage(args.scenes, args.split, args.lookback, args.dt)
    print(
        f"GT instances per wedge group, {args.scenes} {args.split} scenes, camera persistently missing, "
        f"previous frame {args.lookback * args.dt:g} s back"
    )
    print(
        "| camera | "
        + " | ".join(f"{g} now" for g in GROUPS[:2])
        + " | "
        + " | ".join(f"{g} with t-{args.lookback}" for g in GROUPS[:2])
        + " | outside |"
    )
    print("|---" * 6 + "|")
    for cam, now in result["now"].items():
        prev = result["with previous"][cam]
        print(
            f"| {cam} | {now['mostly-covered']} | {now['mostly-unseen']} | {prev['mostly-covered']} | "
            f"{prev['mostly-unseen']} | {now['outside']} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
