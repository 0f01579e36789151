"""Learning curves of the demo baseline under each training recipe: val mAP at fixed steps, and the CPU
cost of a step, every recipe in the same run on the same machine.

A recipe is an option of the ``supervision`` config group (conf/supervision/: which auxiliary supervision
the demo baseline trains with). Each recipe's curve is the run ``safemap-train experiment=demo
supervision=<recipe> trainer.max_steps=<steps> trainer.val_check_interval=<eval-every> data.val_size=100``
(seed and data seed 42) in ``<out>/runs/<recipe>``; its ``val/mAP`` at every validation is read from the
run's CSV log. The curves do not depend on the machine's speed; SIGTERM to the benchmark reaches the
trainings it runs, which write ``last.ckpt`` (exit 143); the same command resumes each unfinished run from
its last checkpoint and skips finished ones (``<run>/curve.json`` is the marker). ``--parallel 2``
trains two recipes at a time (one thread each): the curves are the same, the step costs are not, so the
cost of a step is measured apart, after the curves: ``--cost-steps`` steps of each recipe, one recipe at a
time, in rounds (ABC ABC ...), the median of the rounds kept. Writes ``<out>/convergence.json`` and
``<out>/convergence.png`` (mAP against step and against CPU-seconds of training).

    python benchmarks/bench_convergence.py [--steps 1000] [--eval-every 50] [--recipes none one_to_many ...]
        [--out runs/bench_convergence] [--parallel 1] [--cost-steps 40] [--cost-rounds 3] [--quick]
        [--set key=value ...]
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import signal
import statistics
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from safemap_geo.lit.training import EXIT_SIGTERM  # what a training stopped by SIGTERM exits with
from safemap_geo.utils.io import atomic_write_json

REPO = Path(__file__).resolve().parents[1]
GROUP = REPO / "conf" / "supervision"
TARGET = 0.25  # the val mAP whose first step the table reports

_children: set[subprocess.Popen] = set()
_children_lock = threading.RLock()  # re-entered by the handler when it interrupts its own thread
_stopping = threading.Event()


class Stopped(Exception):
    """The benchmark was sent SIGTERM: its trainings wrote ``last.ckpt`` and the same command resumes them."""


def _forward_sigterm(signum, frame) -> None:
    """SIGTERM to the benchmark reaches the trainings it runs, which write ``last.ckpt`` and exit."""
    _stopping.set()
    with _children_lock:
        for proc in _children:
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)


def recipes_available() -> list[str]:
    """The options of the ``supervision`` config group, ``none`` first."""
    names = sorted(p.stem for p in GROUP.glob("*.yaml"))
    return sorted(names, key=lambda n: n != "none")


def train_command(
    recipe: str, run_dir: Path, steps: int, eval_every: int, extra: list[str], resume: bool = True
) -> list[str]:
    """The ``safemap-train`` command of one recipe's run (with ``resume``: from its last checkpoint when there
    is one)."""
    return [
        sys.executable,
        "-m",
        "safemap_geo.cli.train",
        "experiment=demo",
        f"supervision={recipe}",
        f"model_name={recipe}",
        f"trainer.max_steps={steps}",
        f"trainer.val_check_interval={eval_every}",
        "data.val_size=100",
        "seed=42",
        f"ckpt_path={'last' if resume else 'null'}",
        f"hydra.run.dir={run_dir}",
        *extra,
    ]


def read_curve(run_dir: Path) -> list[tuple[int, float]]:
    """``[(training steps taken, val mAP)]`` of a run, from every version of its CSV log (a resumed run adds
    one). Lightning's CSV rows of a validation carry the index of the step before it (``step`` = steps
    taken - 1)."""
    points: dict[int, float] = {}
    for path in sorted(run_dir.glob("csv/version_*/metrics.csv")):
        with open(path, newline="") as f:
            for row in csv.DictReader(f):
                if row.get("val/mAP"):
                    points[int(row["step"]) + 1] = float(row["val/mAP"])
    return sorted(points.items())


def steps_to(curve: list[tuple[int, float]], target: float) -> int | None:
    """The first evaluated step whose mAP reaches ``target`` (None: never)."""
    return next((step for step, m in curve if m >= target), None)


def map_at(curve: list[tuple[int, float]], step: float) -> float | None:
    """The curve's mAP at ``step``, linear between the evaluated steps (None: outside the evaluated steps)."""
    for (s0, m0), (s1, m1) in zip(curve, curve[1:]):
        if s0 <= step <= s1:
            return m0 + (m1 - m0) * (step - s0) / (s1 - s0)
    return curve[-1][1] if curve and step == curve[-1][0] else None


def default_recipe() -> str:
    """The ``supervision`` option conf/train.yaml trains with when none is chosen."""
    from omegaconf import OmegaConf

    defaults = OmegaConf.load(REPO / "conf" / "train.yaml").defaults
    chosen = [d["supervision"] for d in defaults if not isinstance(d, str) and "supervision" in d]
    if not chosen:
        raise ValueError("conf/train.yaml names no default supervision option")
    return str(chosen[0])


def _run(cmd: list[str], log_path: Path, threads: int | None) -> int:
    env = dict(os.environ)
    if threads:
        env["OMP_NUM_THREADS"] = str(threads)
    log_path.parent.mkdir(parents=True, exist_ok=True)
    with open(log_path, "a") as log:
        with _children_lock:
            if _stopping.is_set():
                raise Stopped
            proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env, cwd=REPO)
            _children.add(proc)
        try:
            rc = proc.wait()
        finally:
            with _children_lock:
                _children.discard(proc)
    if _stopping.is_set():
        raise Stopped
    return rc


def run_curve(recipe: str, args: argparse.Namespace, threads: int | None) -> dict:
    """Train one recipe to ``args.steps`` (or read its finished run) and return its curve record."""
    run_dir = args.out / "runs" / recipe
    marker = run_dir / "curve.json"
    if marker.exists():
        record = json.loads(marker.read_text())
        if record["steps"] == args.steps and record["eval_every"] == args.eval_every:
            return record
    cmd = train_command(recipe, run_dir, args.steps, args.eval_every, args.extra)
    t0 = time.perf_counter()
    rc = _run(cmd, run_dir.with_suffix(".log"), threads)
    if rc != 0:
        raise RuntimeError(f"recipe {recipe}: training failed (exit {rc}); see {run_dir.with_suffix('.log')}")
    curve = read_curve(run_dir)
    cost = json.loads((run_dir / "step_cost.json").read_text())
    record = {
        "recipe": recipe,
        "steps": args.steps,
        "eval_every": args.eval_every,
        "curve": curve,
        "steps_to_target": steps_to(curve, TARGET),
        "final_mAP": curve[-1][1] if curve else None,
        "curve_run_cost": cost,
        "curve_run_threads": threads,
        "wall_s": time.perf_counter() - t0,
        "command": " ".join(cmd[1:]),
    }
    atomic_write_json(marker, record)
    return record


def finished_record(recipe: str, args: argparse.Namespace) -> dict | None:
    """The record a finished run wrote (its ``curve.json`` marker), or None."""
    marker = args.out / "runs" / recipe / "curve.json"
    return json.loads(marker.read_text()) if marker.exists() else None


def partial_record(recipe: str, args: argparse.Namespace) -> dict | None:
    """The record of a run that has not finished (stopped or still training): its curve so far, marked
    ``partial``; None when the recipe has no run yet."""
    run_dir = args.out / "runs" / recipe
    curve = read_curve(run_dir)
    if not curve:
        return None
    return {
        "recipe": recipe,
        "steps": args.steps,
        "eval_every": args.eval_every,
        "curve": curve,
        "steps_to_target": steps_to(curve, TARGET),
        "final_mAP": curve[-1][1],
        "partial": True,
        "command": " ".join(train_command(recipe, run_dir, args.steps, args.eval_every, args.extra)[1:]),
    }


def measure_costs(recipes: list[str], args: argparse.Namespace) -> dict[str, dict]:
    """Per recipe: the median over rounds of the CPU-seconds and wall seconds per step of ``cost_steps``
    training steps (no validation), one recipe at a time in every round."""
    rounds: dict[str, list[dict]] = {r: [] for r in recipes}
    for k in range(args.cost_rounds):
        for recipe in recipes:
            run_dir = args.out / "cost" / f"{recipe}_{k}"
            cmd = train_command(recipe, run_dir, args.cost_steps, args.cost_steps, args.extra, resume=False)
            cmd += ["+trainer.limit_val_batches=0", "callbacks.step_cost.skip_steps=10"]
            if _run(cmd, run_dir.with_suffix(".log"), args.threads) != 0:
                raise RuntimeError(f"recipe {recipe}: cost run failed; see {run_dir.with_suffix('.log')}")
            rounds[recipe].append(json.loads((run_dir / "step_cost.json").read_text()))
    out = {}
    for recipe, parts in rounds.items():
        out[recipe] = {
            key: statistics.median(p[key] for p in parts) for key in ("cpu_s_per_step", "wall_s_per_step")
        }
        out[recipe]["rounds"] = parts
    return out


def plot(records: dict[str, dict], costs: dict[str, dict], path: Path) -> None:
    """mAP against step and against training CPU-seconds (steps x the measured CPU-seconds per step)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4))
    for recipe, rec in records.items():
        steps = [s for s, _ in rec["curve"]]
        maps = [100 * m for _, m in rec["curve"]]
        a.plot(steps, maps, marker=".", label=recipe)
        per = costs.get(recipe, {}).get("cpu_s_per_step")
        if per:
            b.plot([s * per / 60 for s in steps], maps, marker=".", label=recipe)
    for ax, xlabel in ((a, "training step"), (b, "training CPU-minutes (measured cost per step)")):
        ax.axhline(100 * TARGET, color="grey", lw=0.8, ls="--")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("val mAP (%), 100 scenes")
        ax.grid(alpha=0.3)
    a.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def table(
    records: dict[str, dict], costs: dict[str, dict], reference: str | None, default: str | None = None
) -> str:
    """One row per recipe: steps to the target, mAP at the last step, CPU-s per step and its ratio to the
    reference recipe's, and the mAP at the CPU-seconds the reference spent to its last step (the recipe's
    curve read at ``last step * reference cost / its cost``). A recipe pays for its cost when that mAP is
    above the reference's at its last step; ``default`` marks the option the configs train with."""
    ref = costs.get(reference or "", {}).get("cpu_s_per_step")
    ref_curve = records.get(reference or "", {}).get("curve") or []
    budget = ref_curve[-1][0] * ref if ref and ref_curve else None  # the reference's CPU-seconds
    lines = [
        f"| recipe | steps to {100 * TARGET:.0f} % | mAP at step | CPU-s / step | cost vs {reference} "
        f"| mAP at {reference}'s CPU-s | pays for its cost | default |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for recipe, rec in records.items():
        per = costs.get(recipe, {}).get("cpu_s_per_step")
        last = rec["curve"][-1] if rec["curve"] else (None, None)
        reached = rec["steps_to_target"]
        last_step = rec["curve"][-1][0] if rec["curve"] else 0
        reached = reached if reached is not None else f"not by {last_step}"
        equal = map_at(rec["curve"], budget / per) if budget and per else None
        if recipe == reference:
            pays = "(reference)"
        elif equal is None:
            pays = "-"
        else:
            pays = "yes" if equal > ref_curve[-1][1] else "no"
        on = "on" if recipe == default else "off"
        label = f"{recipe} (partial, to step {last_step})" if rec.get("partial") else recipe
        lines.append(
            f"| {label} | {reached} | "
            f"{100 * last[1]:.1f} % at {last[0]} | {f'{per:.2f}' if per else '-'} | "
            f"{f'{per / ref:.2f}x' if per and ref else '-'} | "
            f"{f'{100 * equal:.1f} % at {budget / per:.0f}' if equal is not None else '-'} | {pays} | {on} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--eval-every", type=int, default=50)
    parser.add_argument("--recipes", nargs="*", default=None, help="conf/supervision/ options (default all)")
    parser.add_argument("--out", type=Path, default=REPO / "runs" / "bench_convergence")
    parser.add_argument("--parallel", type=int, default=1, help="recipes trained at a time (curves only)")
    parser.add_argument("--threads", type=int, default=None, help="torch threads of the cost runs")
    parser.add_argument("--cost-steps", type=int, default=40, help="0: no cost pass")
    parser.add_argument("--cost-rounds", type=int, default=3)
    parser.add_argument("--quick", action="store_true", help="a smoke run: 20 steps, 2 small data sets")
    parser.add_argument(
        "--report",
        action="store_true",
        help="train no curve: tabulate the runs as they are (unfinished ones marked partial); the cost pass "
        "still runs unless --cost-steps 0",
    )
    parser.add_argument(
        "--set", dest="extra", action="append", default=[], help="an override for every run (key=value)"
    )
    args = parser.parse_args(argv)
    known = recipes_available()
    recipes = args.recipes or known
    unknown = [r for r in recipes if r not in known]
    if unknown:
        print(f"bench_convergence: unknown recipes {unknown}; conf/supervision has {known}", file=sys.stderr)
        return 2
    if args.quick:
        args.steps, args.eval_every, args.cost_steps, args.cost_rounds = 20, 10, 14, 1
        args.extra = [*args.extra, "data.train_size=40", "data.val_size=8", "data.image_size=[64,176]"]
        args.out = args.out.with_name(args.out.name + "_quick")
    args.out.mkdir(parents=True, exist_ok=True)
    threads = 1 if args.parallel > 1 else args.threads
    signal.signal(signal.SIGTERM, _forward_sigterm)
    try:
        return _bench(recipes, args, threads)
    except Stopped:
        print("bench_convergence: stopped by SIGTERM; run the same command to resume", file=sys.stderr)
        return EXIT_SIGTERM


def _bench(recipes: list[str], args: argparse.Namespace, threads: int | None) -> int:
    """Train (or read) every recipe's curve, measure the costs, write the JSON, the plot and the table."""
    if args.report:
        found = [finished_record(r, args) or partial_record(r, args) for r in recipes]
        done = [rec for rec in found if rec is not None]
    else:
        with ThreadPoolExecutor(max_workers=max(1, args.parallel)) as pool:
            done = list(pool.map(lambda r: run_curve(r, args, threads), recipes))
    records = {rec["recipe"]: rec for rec in done}
    costs_path = args.out / "costs.json"
    if args.cost_steps > 0:
        costs = measure_costs(recipes, args)
        atomic_write_json(costs_path, costs)
    else:
        costs = json.loads(costs_path.read_text()) if costs_path.exists() else {}
    reference = "none" if "none" in records else recipes[0]
    atomic_write_json(
        args.out / "convergence.json",
        {
            "records": records,
            "costs": costs,
            "target": TARGET,
            "reference": reference,
            "nproc": os.cpu_count(),
        },
    )
    plot(records, costs, args.out / "convergence.png")
    print(table(records, costs, reference, default_recipe()))
    print(f"curves and costs: {args.out / 'convergence.json'}, plot: {args.out / 'convergence.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
