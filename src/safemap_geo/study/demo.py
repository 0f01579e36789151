"""The demo (``make demo``): train the demo experiments on SynthRoad, evaluate their last checkpoints.

The plan is ``conf/demo.yaml``: the models in order, each an experiment of ``conf/experiment/`` (a model with
``init_from`` is fine-tuned from an earlier one), the evaluation conditions and the time budget; a model is
added to the demo by adding a line there. Each stage is a console command run in a subprocess (the same code
path as typing it); ``python -m safemap_geo.cli.demo`` runs them (:mod:`safemap_geo.cli.demo`).

Every stage runs a fixed number of steps, so the table is the same on a slow and a fast machine. After its
first 20 steps each training stage logs how long it and the rest of the demo will take at the measured rate,
with a warning when that exceeds ``--budget-min`` (nothing is cut short). The table ends with each model's
trained steps; a run that stopped before its ``max_steps`` (a user's ``trainer.max_time``, an interruption)
is marked there.
"""

from __future__ import annotations

import math
import shlex
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from safemap_geo.study.runner import Stage

__all__ = [
    "build_stages",
    "later_work",
    "load_demo",
    "run_demo",
    "planned_steps",
    "trained_steps",
    "training_summary",
]


_DEMO_KEYS = {"out", "conditions", "budget_min", "eval_cost", "models"}
_MODEL_KEYS = {"name", "experiment", "init_from", "step_cost"}


def load_demo(path: str | Path | None = None) -> dict:
    """The demo's plan, ``conf/demo.yaml`` (or a YAML file), as plain containers, checked.

    Raises:
        ValueError: a missing file, unknown keys, a model without name / experiment, duplicate names, an
            ``init_from`` that names no earlier model, a non-positive cost or budget.
    """
    from omegaconf import OmegaConf

    from safemap_geo.utils.paths import config_dir

    path = Path(path) if path is not None else Path(config_dir()) / "demo.yaml"
    if not path.is_file():
        raise ValueError(f"demo: no file {path}")
    spec = OmegaConf.to_container(OmegaConf.load(path), resolve=True)
    if not isinstance(spec, dict) or set(spec) - _DEMO_KEYS:
        raise ValueError(f"demo {path}: expected a mapping with keys among {sorted(_DEMO_KEYS)}")
    models, seen = spec.get("models") or [], []
    if not models:
        raise ValueError(f"demo {path}: needs at least one model")
    for m in models:
        if not isinstance(m, dict) or not m.get("name") or not m.get("experiment") or set(m) - _MODEL_KEYS:
            raise ValueError(
                f"demo {path}: every model needs a name and an experiment (keys {sorted(_MODEL_KEYS)}), "
                f"got {m!r}"
            )
        if m["name"] in seen:
            raise ValueError(f"demo {path}: duplicate model {m['name']!r}")
        if m.get("init_from") is not None and m["init_from"] not in seen:
            raise ValueError(
                f"demo {path}: {m['name']!r} is fine-tuned from {m['init_from']!r}, which is not an "
                f"earlier model of {seen}"
            )
        if not float(m.get("step_cost", 1.0)) > 0:
            raise ValueError(f"demo {path}: {m['name']!r}: step_cost must be > 0")
        seen.append(m["name"])
    for key in ("budget_min", "eval_cost"):
        if key in spec and not (
            isinstance(spec[key], int | float) and math.isfinite(spec[key]) and spec[key] > 0
        ):
            raise ValueError(f"demo {path}: {key} must be a positive number, got {spec[key]!r}")
    return spec


def planned_steps(experiment: str) -> int:
    """``trainer.max_steps`` of a training experiment, read from the composed config."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from safemap_geo.utils.paths import config_dir

    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(str(config_dir()), version_base="1.3"):
            return int(compose("train", overrides=[f"experiment={experiment}"]).trainer.max_steps)
    finally:
        GlobalHydra.instance().clear()


def later_work(models: Sequence[dict], index: int, steps: Sequence[int], eval_cost: float) -> float:
    """Steps of model ``index`` that cost as much as everything after its training: its evaluation and the
    later models' trainings and evaluations (``steps``: each model's planned steps)."""
    work = eval_cost * (len(models) - index)
    work += sum(n * float(m.get("step_cost", 1.0)) for m, n in zip(models[index + 1 :], steps[index + 1 :]))
    return work / float(models[index].get("step_cost", 1.0))


def build_stages(
    spec: dict | None = None, out: str | None = None, steps: Sequence[int] | None = None
) -> list[Stage]:
    """Train and evaluate each model of the demo plan (:func:`load_demo`); all rows go to
    ``<out>/report.json``.

    A model with ``init_from`` starts from ``<out>/<init_from>/checkpoints/last.ckpt``. ``steps`` (each
    model's planned steps, for the time estimate) are read from the experiments' configs unless given.
    """
    spec = spec if spec is not None else load_demo()
    out = out or spec.get("out", "runs/demo")
    models = spec["models"]
    steps = list(steps) if steps is not None else [planned_steps(m["experiment"]) for m in models]
    conditions = "[" + ",".join(str(c) for c in spec.get("conditions", ["full", "missing"])) + "]"
    eval_cost = float(spec.get("eval_cost", 55.0))
    stages: list[Stage] = []
    for i, m in enumerate(models):
        run_dir = f"{out}/{m['name']}"
        init = (
            (f"model.init_from={out}/{m['init_from']}/checkpoints/last.ckpt",) if m.get("init_from") else ()
        )
        stages.append(
            Stage(
                f"train {m['name']}",
                "safemap_geo.cli.train",
                (
                    f"experiment={m['experiment']}",
                    f"model_name={m['name']}",
                    f"hydra.run.dir={run_dir}",
                    "ckpt_path=last",
                    *init,
                    f"callbacks.step_estimate.later_steps={later_work(models, i, steps, eval_cost):.0f}",
                    "callbacks.step_estimate.label=demo",
                ),
                takes_extra=True,
            )
        )
        stages.append(
            Stage(
                f"evaluate {m['name']}",
                "safemap_geo.cli.evaluate",
                (
                    f"ckpt_path={run_dir}/checkpoints/last.ckpt",
                    f"model_name={m['name']}",
                    f"hydra.run.dir={out}",
                    "split=test",
                    f"eval.conditions={conditions}",
                ),
            )
        )
    stages.append(
        Stage(
            "G-PVR reference points",
            "safemap_geo.cli.gpvr_figure",
            ("--missing", "CAM_FRONT", "--out", f"{out}/gpvr_reference_points.png"),
        )
    )
    return stages


def run_demo(spec: dict, out: str, budget_min: float, override: Sequence[str] = ()) -> int:
    """Run the demo's stages in order; print the report and the training summary. Returns an exit status.

    Each training stage is told the time left of ``budget_min`` (it warns when its first steps say the
    demo will not fit; nothing is cut short).
    """
    if not (math.isfinite(budget_min) and budget_min > 0):
        raise ValueError(f"demo: the budget must be a positive number of minutes, got {budget_min}")
    start = time.perf_counter()
    for s in build_stages(spec, out):
        left = max(budget_min * 60 - (time.perf_counter() - start), 1.0)
        budget = (
            (f"callbacks.step_estimate.budget_s={left:.0f}",) if s.module == "safemap_geo.cli.train" else ()
        )
        cmd = s.command((*budget, *override))
        print(f"\n=== {s.name}: {shlex.join(cmd)}", flush=True)
        t0 = time.perf_counter()
        rc = subprocess.call(cmd)
        print(
            f"=== {s.name}: {'done' if rc == 0 else f'failed (exit {rc})'} in "
            f"{time.perf_counter() - t0:.0f} s",
            flush=True,
        )
        if rc != 0:
            return rc
    report = Path(out) / "report.md"
    if not report.is_file():
        print(f"no {report} was written", file=sys.stderr)
        return 1
    print(f"\n{report}:\n")
    print(report.read_text())
    print(training_summary(out, [m["name"] for m in spec["models"]]))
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


def training_summary(out: str | Path, names: Sequence[str] | None = None) -> str:
    """One line per model (default: the demo plan's): steps trained of those planned; a run that stopped early
    is marked CUT SHORT."""
    names = list(names) if names is not None else [m["name"] for m in load_demo()["models"]]
    lines = [
        "training steps (every stage runs a fixed number of steps; a shorter one is not the documented "
        "result):"
    ]
    for model_name in names:
        done, planned = trained_steps(Path(out) / model_name)
        if done is None:
            lines.append(f"  {model_name}: no checkpoint")
            continue
        if planned is not None and done < planned:
            lines.append(f"  {model_name}: {done} of {planned} steps, CUT SHORT")
        else:
            lines.append(
                f"  {model_name}: {done}" + (f" of {planned}" if planned is not None else "") + " steps"
            )
    return "\n".join(lines)
