"""``make demo``: train the ``demo`` experiments on SynthRoad, evaluate their last checkpoints on the test split.

Each stage is a console command run in a subprocess (the same code path as typing it), so the demo is a
list of :class:`Stage` and is extended by appending stages (e.g. SafeMap)::

    python -m safemap_geo.cli.demo                 # runs/demo/{report.json, report.md, *.png}
    python -m safemap_geo.cli.demo --list          # print the commands only
    python -m safemap_geo.cli.demo --out runs/d2 --override data.train_size=64 --override trainer.max_steps=5

Training stages pass ``ckpt_path=last``: an interrupted demo resumes, and a finished one is not trained
again (delete the output folder to start over).
"""

from __future__ import annotations

import argparse
import shlex
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["Stage", "build_stages", "main"]


@dataclass(frozen=True)
class Stage:
    """One step of the demo: ``python -m <module> <overrides...>``.

    Attributes:
        name: shown in the log.
        module: the ``safemap_geo.cli`` module to run.
        overrides: Hydra overrides.
        takes_extra: whether ``--override`` values are appended (training stages).
    """

    name: str
    module: str
    overrides: tuple[str, ...] = field(default_factory=tuple)
    takes_extra: bool = False

    def command(self, extra: Sequence[str] = ()) -> list[str]:
        return [sys.executable, "-m", self.module, *self.overrides, *(extra if self.takes_extra else ())]


DEMO_MODELS: tuple[tuple[str, str], ...] = (
    ("baseline", "demo"),                    # MapTR-style baseline, ~9 min
    ("baseline+maskaug", "demo_maskaug"),    # fine-tuned with random view masking (the reviewers' control)
    ("safemap-image", "demo_safemap"),       # fine-tuned with G-PVR (image-space Gaussian) + D-BEVC
)


def build_stages(out: str = "runs/demo", models: Sequence[tuple[str, str]] = DEMO_MODELS,
                 conditions: str = "[full,missing]") -> list[Stage]:
    """Train and evaluate each ``(model_name, experiment)``; all rows go to ``<out>/report.json``.

    The fine-tuning experiments start from ``runs/demo/baseline/checkpoints/last.ckpt`` (their
    ``model.init_from``), so with another ``out`` they get ``model.init_from=<out>/baseline/...``.
    """
    stages: list[Stage] = []
    for model_name, experiment in models:
        run_dir = f"{out}/{model_name}"
        init = () if experiment == "demo" else (f"model.init_from={out}/baseline/checkpoints/last.ckpt",)
        stages.append(Stage(
            f"train {model_name}", "safemap_geo.cli.train",
            (f"experiment={experiment}", f"model_name={model_name}", f"hydra.run.dir={run_dir}", "ckpt_path=last",
             *init),
            takes_extra=True,
        ))
        stages.append(Stage(
            f"evaluate {model_name}", "safemap_geo.cli.evaluate",
            (f"ckpt_path={run_dir}/checkpoints/last.ckpt", f"model_name={model_name}", f"hydra.run.dir={out}", "split=test",
             f"eval.conditions={conditions}"),
        ))
    stages.append(Stage("G-PVR reference points", "safemap_geo.cli.gpvr_figure",
                        ("--missing", "CAM_FRONT", "--out", f"{out}/gpvr_reference_points.png")))
    return stages


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="safemap-demo", description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="runs/demo", help="output folder (default runs/demo)")
    parser.add_argument("--override", action="append", default=[], help="extra Hydra override for training stages")
    parser.add_argument("--list", action="store_true", help="print the stage commands and exit")
    args = parser.parse_args(argv)
    stages = build_stages(args.out)
    if args.list:
        for s in stages:
            print(f"# {s.name}\n{shlex.join(s.command(args.override))}")
        return 0
    for s in stages:
        cmd = s.command(args.override)
        print(f"\n=== {s.name}: {shlex.join(cmd)}", flush=True)
        t0 = time.perf_counter()
        rc = subprocess.call(cmd)
        print(f"=== {s.name}: {'done' if rc == 0 else f'failed (exit {rc})'} in {time.perf_counter() - t0:.0f} s",
              flush=True)
        if rc != 0:
            return rc
    report = Path(args.out) / "report.md"
    if report.is_file():
        print(f"\n{report}:\n")
        print(report.read_text())
    else:
        print(f"no {report} was written", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
