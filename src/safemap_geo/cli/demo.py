"""``make demo``: train the ``demo`` experiments on SynthRoad, evaluate their last checkpoints on the test split.

Each stage is a console command run in a subprocess (the same code path as typing it), so the demo is a
list of :class:`Stage` and is extended by appending stages (e.g. SafeMap)::

    python -m safemap_geo.cli.demo                 # runs/demo/{report.json, report.md, *.png}
    python -m safemap_geo.cli.demo --list          # print the commands only
    python -m safemap_geo.cli.demo --out runs/d2 --override data.train_size=64 --override trainer.max_steps=5

Training stages pass ``ckpt_path=last``: an interrupted demo resumes, and a finished one is not trained
again (delete the output folder to start over).

Every stage runs a fixed number of steps, so the table is the same on a slow and a fast machine. After its
first 20 steps each training stage logs how long it and the rest of the demo will take at the measured rate,
with a warning when that exceeds ``--budget-min`` (nothing is cut short). The table ends with each model's
trained steps; a run that stopped before its ``max_steps`` (a user's ``trainer.max_time``, an interruption)
is marked there.
"""

from __future__ import annotations

import argparse
import math
import shlex
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["Stage", "build_stages", "later_work", "main", "trained_steps", "training_summary"]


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
    ("baseline", "demo"),                    # MapTR-style baseline, 1000 steps
    ("baseline+maskaug", "demo_maskaug"),    # fine-tuned with random view masking (the reviewers' control)
    ("safemap-image", "demo_safemap"),       # fine-tuned with G-PVR (image-space Gaussian) + D-BEVC
)

# Work of each stage in baseline training steps, for the time estimate only (never for what is computed):
# planned steps x the cost of one step relative to a baseline step, and an evaluation (measured 2026-12-12:
# baseline 0.47 s/step, maskaug 0.37, SafeMap 0.44, an evaluation 26 s).
STAGE_WORK: dict[str, tuple[int, float]] = {"demo": (1000, 1.0), "demo_maskaug": (300, 0.8),
                                           "demo_safemap": (300, 0.95)}
EVAL_WORK = 55.0


def later_work(models: Sequence[tuple[str, str]], index: int) -> float:
    """Baseline-step equivalents of everything after training stage ``index``: its evaluation, the later stages."""
    work = EVAL_WORK * (len(models) - index)
    for _, experiment in models[index + 1:]:
        steps, cost = STAGE_WORK.get(experiment, (0, 1.0))
        work += steps * cost
    first_cost = STAGE_WORK.get(models[index][1], (0, 1.0))[1]
    return work / first_cost


def build_stages(out: str = "runs/demo", models: Sequence[tuple[str, str]] = DEMO_MODELS,
                 conditions: str = "[full,missing]") -> list[Stage]:
    """Train and evaluate each ``(model_name, experiment)``; all rows go to ``<out>/report.json``.

    The fine-tuning experiments start from ``runs/demo/baseline/checkpoints/last.ckpt`` (their
    ``model.init_from``), so with another ``out`` they get ``model.init_from=<out>/baseline/...``.
    """
    stages: list[Stage] = []
    for i, (model_name, experiment) in enumerate(models):
        run_dir = f"{out}/{model_name}"
        init = () if experiment == "demo" else (f"model.init_from={out}/baseline/checkpoints/last.ckpt",)
        stages.append(Stage(
            f"train {model_name}", "safemap_geo.cli.train",
            (f"experiment={experiment}", f"model_name={model_name}", f"hydra.run.dir={run_dir}", "ckpt_path=last",
             *init, f"callbacks.step_estimate.later_steps={later_work(models, i):.0f}",
             "callbacks.step_estimate.label=demo"),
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
    parser.add_argument("--budget-min", type=float, default=15.0,
                        help="minutes the demo should take; a warning when the first steps say it will not (15)")
    args = parser.parse_args(argv)
    if not (math.isfinite(args.budget_min) and args.budget_min > 0):
        parser.error(f"--budget-min must be a positive number of minutes, got {args.budget_min}")
    stages = build_stages(args.out)
    if args.list:
        for s in stages:
            print(f"# {s.name}\n{shlex.join(s.command(args.override))}")
        return 0
    start = time.perf_counter()
    for s in stages:
        left = max(args.budget_min * 60 - (time.perf_counter() - start), 1.0)
        budget = (f"callbacks.step_estimate.budget_s={left:.0f}",) if s.module == "safemap_geo.cli.train" else ()
        cmd = s.command((*budget, *args.override))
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
    print(training_summary(args.out))
    print(f"demo: {(time.perf_counter() - start) / 60:.1f} min")
    return 0


def trained_steps(run_dir: str | Path) -> tuple[int | None, int | None]:
    """``(steps trained, planned max_steps)`` of a training run directory (None where unknown)."""
    from omegaconf import OmegaConf

    run_dir = Path(run_dir)
    planned = None
    config = run_dir / ".hydra" / "config.yaml"
    if config.is_file():
        value = OmegaConf.select(OmegaConf.load(config), "trainer.max_steps")
        planned = int(value) if isinstance(value, int) and value > 0 else None
    done = None
    last = run_dir / "checkpoints" / "last.ckpt"
    if last.is_file():
        from safemap_geo.lit.checkpoint import load_checkpoint

        try:
            done = int(load_checkpoint(last).get("global_step", 0))
        except ValueError:
            done = None
    return done, planned


def training_summary(out: str | Path, models: Sequence[tuple[str, str]] = DEMO_MODELS) -> str:
    """One line per model: steps trained of those planned; a run that stopped early is marked CUT SHORT."""
    lines = ["training steps (every stage runs a fixed number of steps; a shorter one is not the documented result):"]
    for model_name, _ in models:
        done, planned = trained_steps(Path(out) / model_name)
        if done is None:
            lines.append(f"  {model_name}: no checkpoint")
            continue
        if planned is not None and done < planned:
            lines.append(f"  {model_name}: {done} of {planned} steps, CUT SHORT")
        else:
            lines.append(f"  {model_name}: {done}" + (f" of {planned}" if planned is not None else "") + " steps")
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
