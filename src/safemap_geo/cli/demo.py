"""``make demo``: train the demo experiments on SynthRoad, evaluate their last checkpoints on the test split.

The plan is ``conf/demo.yaml`` (see :mod:`safemap_geo.study.demo`)::

    python -m safemap_geo.cli.demo                 # runs/demo/{report.json, report.md, *.png}
    python -m safemap_geo.cli.demo --list          # print the commands only
    python -m safemap_geo.cli.demo --out runs/d2 --override data.train_size=64 --override trainer.max_steps=5
    python -m safemap_geo.cli.demo --plan my_demo.yaml

Training stages pass ``ckpt_path=last``: an interrupted demo resumes, and a finished one is not trained
again (delete the output folder to start over).
"""

from __future__ import annotations

import argparse
import shlex
import sys
from collections.abc import Sequence

__all__ = ["main"]


def main(argv: Sequence[str] | None = None) -> int:
    from safemap_geo.study.demo import build_stages, load_demo, run_demo

    parser = argparse.ArgumentParser(prog="safemap-demo", description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=None, help="output folder (default: the plan's out, runs/demo)")
    parser.add_argument(
        "--override", action="append", default=[], help="extra Hydra override for training stages"
    )
    parser.add_argument("--list", action="store_true", help="print the stage commands and exit")
    parser.add_argument("--plan", default=None, help="the demo plan, a YAML file (default conf/demo.yaml)")
    parser.add_argument(
        "--budget-min",
        type=float,
        default=None,
        help="minutes the demo should take; a warning when the first steps say it will not "
        "(default: the plan's budget_min)",
    )
    args = parser.parse_args(argv)
    try:
        spec = load_demo(args.plan)
        out = args.out or spec.get("out", "runs/demo")
        if args.list:
            for s in build_stages(spec, out):
                print(f"# {s.name}\n{shlex.join(s.command(args.override))}")
            return 0
        budget = args.budget_min if args.budget_min is not None else float(spec.get("budget_min", 15.0))
        return run_demo(spec, out, budget, args.override)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
