"""``safemap-study`` / ``make study``: seeded comparisons of SafeMap against its controls, read from config.

A study is a file ``conf/study/<name>.yaml`` (or any YAML path): a reference baseline, the arms (each a
fine-tuning experiment plus the overrides that make the arm), seeds, steps, the evaluation split and the
conditions. Every arm fine-tunes the same reference checkpoint; every run's ``last.ckpt`` (the same number of
steps in every arm, no selection on validation) is evaluated into one ``<out>/report.json`` whose rows carry
the training seed, so the summary is a mean ± std over seeds.

- ``robust`` (the default, ``make study``): view masking alone, SafeMap with the image-space and the ray-space
  sampler (two seeds), and the G-PVR-only / D-BEVC-only ablations (first seed);
- ``decisive`` (docs/temporal.md): naive vs informed masking controls, SafeMap image vs ray, sequence arms
  with BEV fusion and temporal ray G-PVR, with the AP split by wedge group.

::

    python -m safemap_geo.cli.study --jobs 2         # two stages at once (threads: the study file's)
    python -m safemap_geo.cli.study --list           # print the commands only
    python -m safemap_geo.cli.study --seeds 0 --override trainer.max_steps=300
    python -m safemap_geo.cli.study --study decisive --list
    python -m safemap_geo.cli.study --study decisive --smoke --out /tmp/s --seeds 0 --arms temporal-ray-gpvr

Finished stages leave a marker in ``<out>/.done/``, so a rerun skips them (delete the folder to redo them),
and training stages pass ``ckpt_path=last``: an interrupted training resumes. The reference's training is a
stage like the others: a reference that exists but has not reached its planned steps (a study interrupted
while training it, or one trained elsewhere and cut short) is trained on to them, and one that has them
resumes and stops at once; ``--status`` shows each stage's state. SIGTERM stops the running stages (a
training writes ``last.ckpt``) and starts nothing new. Every stage process that ends is recorded with its
wall and CPU time in ``<out>/cost.json``; ``--status`` and ``--summary`` add up what the study has spent.
``--smoke`` runs a study at toy size, a few steps per stage, to check the whole chain; ``--arms`` keeps some
arms only.
"""

from __future__ import annotations

import argparse
import os
import resource
import shlex
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

from safemap_geo.cli.demo import Stage
from safemap_geo.cli.study_state import marker_path, record_cost, study_status, summarize_study
from safemap_geo.cli.train import EXIT_SIGTERM

__all__ = [
    "DEFAULT_STUDY",
    "StudyStage",
    "build_config_study",
    "load_study",
    "main",
    "run_stages",
    "study_status",
    "summarize_study",
]

REFERENCE_RUN = "runs/reference/baseline"


@dataclass(frozen=True)
class StudyStage:
    """A :class:`~safemap_geo.cli.demo.Stage` with the names of the stages it waits for and the torch thread
    count it runs with (None: the environment's)."""

    stage: Stage
    after: tuple[str, ...] = field(default_factory=tuple)
    threads: int | None = None

    @property
    def name(self) -> str:
        return self.stage.name


_STUDY_KEYS = {
    "out",
    "compare",
    "reference",
    "split",
    "eval_size",
    "seeds",
    "protocol",
    "screen_steps",
    "wedge_split",
    "sequence",
    "conditions",
    "arms",
    "smoke",
    "threads",
    "reference_threads",
}
DEFAULT_STUDY = "robust"
_ARM_KEYS = {"name", "experiment", "overrides", "decides", "sequence"}
_COMPARE_KEYS = {"a", "b", "conditions", "target"}


def load_study(name: str) -> dict:
    """The study spec of ``conf/study/<name>.yaml`` (or of a YAML file path), as plain containers, checked.

    Raises:
        ValueError: no such study, unknown keys, an arm without name / experiment, duplicate arm names.
    """
    from omegaconf import OmegaConf

    from safemap_geo.utils.paths import config_dir

    path = name if name.endswith((".yaml", ".yml")) else os.path.join(config_dir(), "study", f"{name}.yaml")
    if not os.path.isfile(path):
        known = sorted(f[:-5] for f in os.listdir(os.path.join(config_dir(), "study")) if f.endswith(".yaml"))
        raise ValueError(f"study {name!r}: no file {path} (known studies: {known})")
    spec = OmegaConf.to_container(OmegaConf.load(path), resolve=True)
    if not isinstance(spec, dict):
        raise ValueError(f"study {path}: not a mapping")
    unknown = set(spec) - _STUDY_KEYS
    if unknown:
        raise ValueError(f"study {path}: unknown keys {sorted(unknown)}; known: {sorted(_STUDY_KEYS)}")
    arms = spec.get("arms") or []
    if not arms:
        raise ValueError(f"study {path}: needs at least one arm")
    names = []
    for arm in arms:
        if not isinstance(arm, dict) or not arm.get("name") or not arm.get("experiment"):
            raise ValueError(f"study {path}: every arm needs a name and an experiment, got {arm!r}")
        bad = set(arm) - _ARM_KEYS
        if bad:
            raise ValueError(
                f"study {path}: arm {arm['name']!r} has unknown keys {sorted(bad)}; known: "
                f"{sorted(_ARM_KEYS)}"
            )
        names.append(arm["name"])
    if len(set(names)) != len(names):
        raise ValueError(f"study {path}: duplicate arm names in {names}")
    for c in spec.get("compare") or []:
        if not isinstance(c, dict) or set(c) - _COMPARE_KEYS or not {"a", "b"} <= set(c):
            raise ValueError(
                f"study {path}: a comparison needs a and b (keys {sorted(_COMPARE_KEYS)}), got {c!r}"
            )
        unknown_arms = sorted({c["a"], c["b"]} - set(names))  # arms only: they share the seeds
        if unknown_arms:
            raise ValueError(f"study {path}: comparison {c!r} names unknown arms {unknown_arms}")
        if c.get("target") is not None and not isinstance(c["target"], (int, float)):
            raise ValueError(f"study {path}: comparison target must be a number of mAP points, got {c!r}")
    for key in ("threads", "reference_threads"):
        value = spec.get(key)
        if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
            raise ValueError(
                f"study {path}: {key} must be an integer >= 1 (torch threads per stage), got {value!r}"
            )
    return spec


def _conditions(items) -> str:
    return "eval.conditions=[" + ",".join(f'"{c}"' if ":" in str(c) else str(c) for c in items) + "]"


def build_config_study(
    spec: dict,
    out: str | None = None,
    seeds: Sequence[int] | None = None,
    smoke: bool = False,
    arms: Sequence[str] | None = None,
    reference: str | None = None,
    eval_size: int | None = None,
) -> list[StudyStage]:
    """The stages of a study spec (:func:`load_study`): train + evaluate the reference, then the first seed
    of every arm (deciding arms first), then the further seeds of the deciding arms.

    Deciding arms (``decides: true``) run every seed at their experiment's steps; the others run the first
    seed at ``screen_steps`` (null: their experiment's steps). Sequence arms (``sequence: true``) train and
    evaluate with the spec's ``sequence`` override and its sequence conditions. The first seed of a deciding
    arm and the reference also get the ``first_seed`` conditions (corruptions; dropped with ``smoke``). Every
    evaluation scores the run's last checkpoint on ``split``, with the AP split by wedge group unless
    ``wedge_split: false``, into ``<out>/report.json``, and saves its match records for the summary's scene
    bootstrap. ``reference`` / ``eval_size`` replace the spec's
    reference run and evaluation size.

    Every stage runs with a fixed torch thread count, ``threads`` (default 1), the reference's training with
    ``reference_threads`` (default ``threads``): a CPU kernel split over another number of threads sums in
    another order, so the count is part of what a stage computes and must not follow the machine's cores or
    which stages happen to run beside it.
    """
    out = out or spec.get("out", "runs/study")
    seeds = list(seeds if seeds is not None else spec.get("seeds", [0]))
    if not seeds or len(set(seeds)) != len(seeds) or any(int(x) < 0 for x in seeds):
        raise ValueError(f"study: seeds must be distinct non-negative integers, got {seeds}")
    chosen = [a for a in spec["arms"] if arms is None or a["name"] in arms]
    missing = sorted(set(arms or ()) - {a["name"] for a in spec["arms"]})
    if missing:
        raise ValueError(f"study: unknown arms {missing}; this study has {[a['name'] for a in spec['arms']]}")
    ref = spec.get("reference", {})
    ref_run, ref_exp = reference or ref.get("run", REFERENCE_RUN), ref.get("experiment", "reference")
    if smoke:  # a toy reference of its own, never the real one
        ref_run = f"{out}/reference"
    split = str(spec.get("split", "test"))
    size = int(eval_size if eval_size is not None else spec.get("eval_size", 200))
    if size < 1:
        raise ValueError(f"study: the evaluation size must be >= 1, got {size}")
    threads = int(spec.get("threads") or 1)
    ref_threads = int(spec.get("reference_threads") or threads)
    conds = spec.get("conditions", {})
    first = [] if smoke else list(conds.get("first_seed", []))
    tiny_train = tuple(spec.get("smoke", {}).get("train", [])) if smoke else ()
    tiny_eval = tuple(spec.get("smoke", {}).get("eval", [])) if smoke else ()
    wedge = ("eval.wedge_split=true",) if spec.get("wedge_split", True) else ()
    common_eval = (
        f"split={split}",
        f"data.{split}_size={size}",
        "eval.num_vis=0",
        *wedge,
        "eval.save_matches=true",  # the match records of the summary's scene bootstrap
        f"hydra.run.dir={out}",
    )
    last = f"{ref_run}/checkpoints/last.ckpt"
    stages = [
        StudyStage(
            Stage(
                "train baseline",
                "safemap_geo.cli.train",
                (f"experiment={ref_exp}", f"hydra.run.dir={ref_run}", "ckpt_path=last", *tiny_train),
                takes_extra=False,
            ),
            threads=ref_threads,
        ),
        StudyStage(
            Stage(
                "evaluate baseline",
                "safemap_geo.cli.evaluate",
                (
                    f"ckpt_path={last}",
                    "model_name=baseline",
                    _conditions([*conds.get("single", ["full"]), *first]),
                    *common_eval,
                    *tiny_eval,
                ),
            ),
            after=("train baseline",),
            threads=threads,
        ),
    ]
    # the first seed of every arm (deciding arms first) comes before the further seeds of the deciding arms,
    # so a partial study has every arm's first-seed result
    runs = [(a, seeds[0]) for a in chosen if a.get("decides")]
    runs += [(a, seeds[0]) for a in chosen if not a.get("decides")]
    runs += [(a, x) for x in seeds[1:] for a in chosen if a.get("decides")]
    protocol = (f"protocol={spec['protocol']}",) if spec.get("protocol") else ()
    for arm, seed in runs:
        name, run = arm["name"], f"{out}/{arm['name']}-s{seed}"
        seq = bool(arm.get("sequence"))
        screen = spec.get("screen_steps", 1200)
        steps = () if arm.get("decides") or screen is None else (f"trainer.max_steps={int(screen)}",)
        data = (spec["sequence"],) if seq else ()
        train = f"train {name} s{seed}"
        stages.append(
            StudyStage(
                Stage(
                    train,
                    "safemap_geo.cli.train",
                    (
                        f"experiment={arm['experiment']}",
                        *protocol,
                        f"model_name={name}",
                        f"seed={seed}",
                        f"model.init_from={last}",
                        *data,
                        *arm.get("overrides", []),
                        *steps,
                        f"hydra.run.dir={run}",
                        "ckpt_path=last",
                        *tiny_train,
                    ),
                    takes_extra=True,
                ),
                after=("train baseline",),
                threads=threads,
            )
        )
        cond = list(conds.get("sequence" if seq else "single", ["full", "missing"]))
        if arm.get("decides") and seed == seeds[0]:
            cond += first
        stages.append(
            StudyStage(
                Stage(
                    f"evaluate {name} s{seed}",
                    "safemap_geo.cli.evaluate",
                    (
                        f"ckpt_path={run}/checkpoints/last.ckpt",
                        f"model_name={name}",
                        _conditions(cond),
                        *common_eval,
                        *tiny_eval,
                    ),
                ),
                after=(train,),
                threads=threads,
            )
        )
    return stages


def _children_cpu_s() -> float:
    """User + system CPU seconds of this process's ended and reaped children (and theirs)."""
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def run_stages(
    stages: Sequence[StudyStage],
    extra: Sequence[str] = (),
    jobs: int = 1,
    markers: str | os.PathLike | None = None,
    ledger: str | os.PathLike | None = None,
) -> int:
    """Run the stages, up to ``jobs`` at a time in dependency order; returns the first failing exit code.

    With ``markers`` (a folder) every stage that succeeds leaves an empty file named after it there, and a
    stage whose file exists is skipped: a rerun of an interrupted study picks up where it stopped (delete the
    folder to redo everything). With ``ledger`` (the study's output folder) every stage process that ends
    is recorded in its ``cost.json`` (:func:`~safemap_geo.cli.study_state.record_cost`).

    Each stage with a ``threads`` count runs with ``OMP_NUM_THREADS`` / ``MKL_NUM_THREADS`` set to it,
    whatever ``jobs`` and the machine's cores: ``jobs`` decides how fast a study runs, never what it computes
    (on 2 cores two one-thread jobs beat one two-thread job by about 40%). A failed stage stops new stages
    from starting; the running ones finish. SIGTERM (to the runner, or to its process group) does the same:
    the running stages get it (a training writes ``last.ckpt``), their ends are recorded, and the runner
    returns 143 (128 + SIGTERM).
    """
    if jobs < 1:
        raise ValueError(f"study: --jobs must be >= 1, got {jobs}")
    pending = list(stages)
    running: dict[str, tuple[subprocess.Popen, float, float, int | None]] = {}
    done: set[str] = set()
    failed = 0
    stopping, signalled = False, set()

    def on_sigterm(signum, frame):  # only a flag: the loop below acts on it (printing here could re-enter)
        nonlocal stopping
        stopping = True

    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, on_sigterm) if main_thread else None
    try:
        while pending or running:
            if stopping:
                if not signalled:
                    print(
                        "\n=== SIGTERM: stopping the running stages; run the same command to resume",
                        flush=True,
                    )
                for name, (proc, *_) in running.items():
                    # not reaped yet, so the pid is still this child's (os.kill, not send_signal, which
                    # could reap it outside the CPU-time bracket below); a training writes last.ckpt
                    if name not in signalled and proc.returncode is None:
                        os.kill(proc.pid, signal.SIGTERM)
                    signalled.add(name)
            blocked = failed or stopping
            ready = [s for s in pending if all(a in done for a in s.after)] if not blocked else []
            while ready and len(running) < jobs:
                s = ready.pop(0)
                pending.remove(s)
                skip = marker_path(markers, s.name)
                if skip and os.path.isfile(skip):
                    print(f"\n=== {s.name}: skipped ({skip} exists)", flush=True)
                    done.add(s.name)
                    ready = [r for r in pending if all(a in done for a in r.after)]
                    continue
                cmd = s.stage.command(extra)
                print(f"\n=== {s.name}: {shlex.join(cmd)}", flush=True)
                env = dict(os.environ)
                if s.threads is not None:
                    env["OMP_NUM_THREADS"] = env["MKL_NUM_THREADS"] = str(s.threads)
                running[s.name] = (
                    subprocess.Popen(cmd, env=env),
                    time.perf_counter(),
                    time.time(),
                    s.threads,
                )
            if not running:
                if stopping:
                    return EXIT_SIGTERM
                if failed or pending:  # a failure, or stages waiting on one that failed
                    return failed or 1
                break
            time.sleep(0.2)
            for name, (proc, t0, started, threads) in list(running.items()):
                cpu0 = _children_cpu_s()
                rc = proc.poll()  # reaps the process when it has ended: the CPU counter then holds it
                if rc is None:
                    continue
                del running[name]
                wall = time.perf_counter() - t0
                if ledger is not None:
                    try:
                        record_cost(ledger, name, started, wall, _children_cpu_s() - cpu0, threads, rc)
                    except OSError as exc:  # a lost record must not stop the stages still running
                        print(f"=== {name}: cost record not written ({exc})", flush=True)
                print(
                    f"=== {name}: {'done' if rc == 0 else f'failed (exit {rc})'} in {wall:.0f} s", flush=True
                )
                if rc == 0:
                    done.add(name)
                    marker = marker_path(markers, name)
                    if marker:
                        os.makedirs(os.path.dirname(marker), exist_ok=True)
                        open(marker, "w").close()
                elif not failed and not stopping:
                    failed = rc
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, previous)
    return EXIT_SIGTERM if stopping else failed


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
