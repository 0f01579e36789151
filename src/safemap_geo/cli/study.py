"""``safemap-study`` / ``make study``: seeded comparisons of SafeMap against its controls, read from config.

The study files, the stages and their resumption are described in :mod:`safemap_geo.study.plan`::

    python -m safemap_geo.cli.study --jobs 2         # two stages at once (threads: the study file's)
    python -m safemap_geo.cli.study --list           # print the commands only
    python -m safemap_geo.cli.study --seeds 0 --override trainer.max_steps=300
    python -m safemap_geo.cli.study --study decisive --list
    python -m safemap_geo.cli.study --study decisive --smoke --out /tmp/s --seeds 0 --arms temporal-ray-gpvr
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
from collections.abc import Sequence

from safemap_geo.study.plan import DEFAULT_STUDY, build_config_study, load_study
from safemap_geo.study.runner import run_stages
from safemap_geo.study.summary import study_status, summarize_study

__all__ = ["main"]


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="safemap-study", description=__doc__.splitlines()[0])
    parser.add_argument(
        "--study",
        default=DEFAULT_STUDY,
        help=f"a study of conf/study/ (default {DEFAULT_STUDY}; e.g. decisive) or a YAML file",
    )
    parser.add_argument("--out", default=None, help="output folder (default: the study's `out`)")
    parser.add_argument(
        "--seeds", type=int, nargs="+", default=None, help="training seeds (default: the study's)"
    )
    parser.add_argument("--reference", default=None, help="the baseline run folder (default: the study's)")
    parser.add_argument(
        "--test-size", type=int, default=None, help="scenes per condition (default: the study's)"
    )
    parser.add_argument("--jobs", type=int, default=1, help="stages run at once (default 1)")
    parser.add_argument(
        "--override", action="append", default=[], help="extra Hydra override for the fine-tunes"
    )
    parser.add_argument("--list", action="store_true", help="print the stage commands and exit")
    parser.add_argument("--smoke", action="store_true", help="the study at toy size, a few steps per stage")
    parser.add_argument("--arms", nargs="+", default=None, help="run these arms only")
    parser.add_argument("--status", action="store_true", help="print what is done, in progress and pending")
    parser.add_argument(
        "--summary",
        action="store_true",
        help="write <out>/comparisons.md from the results so far (paired by seed, wedge groups); run nothing",
    )
    args = parser.parse_args(argv)
    try:
        spec = load_study(args.study)
        args.out = args.out or spec.get("out") or "runs/study"
        stages = build_config_study(
            spec,
            args.out,
            args.seeds,
            smoke=args.smoke,
            arms=args.arms,
            reference=args.reference,
            eval_size=args.test_size,
        )
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.status or args.summary:
        try:
            print(study_status(stages, args.out) if args.status else summarize_study(spec, args.out))
        except ValueError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        return 0
    if args.list:
        for s in stages:
            print(
                f"# {s.name}{' (after ' + ', '.join(s.after) + ')' if s.after else ''}\n"
                f"{'' if s.threads is None else f'OMP_NUM_THREADS={s.threads} '}"
                f"{shlex.join(s.stage.command(args.override))}"
            )
        return 0
    rc = run_stages(
        stages, args.override, args.jobs, markers=os.path.join(args.out, ".done"), ledger=args.out
    )
    report = os.path.join(args.out, "report.md")
    if rc == 0 and os.path.isfile(report):
        with open(report) as f:
            print(f"\n{report}:\n\n{f.read()}")
        if spec.get("compare"):
            print(summarize_study(spec, args.out))
    return rc


if __name__ == "__main__":
    raise SystemExit(main())
