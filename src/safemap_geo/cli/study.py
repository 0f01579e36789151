"""``make study``: the measured comparison of SafeMap against its controls, seeds included.

The reference baseline (``experiment=reference``) is fine-tuned in every arm for the same steps with the
same random view masking (``experiment=robust_maskaug`` / ``robust_safemap``); the arms differ only in the
SafeMap modules:

- ``baseline+maskaug``: view masking alone (the reviewers' control);
- ``safemap-image``: G-PVR with the paper's image-space Gaussian sampler + D-BEVC;
- ``safemap-ray``: G-PVR with the 3D ray-space sampler + D-BEVC;
- ``gpvr-only`` / ``dbevc-only``: the module ablations (first seed only).

Every arm's ``last.ckpt`` (the end of training: the same number of steps in every arm, no selection on
validation) is evaluated on the ``test`` split into one ``<out>/report.json`` (rows carry the training seed, so the summary is a mean ± std over seeds): ``full``, each ``missing:<CAM>``, ``random:1..5``, and for the reference baseline
and the first seed of the main arms the 24 MapBench corruptions too (the baseline is the mCE reference)::

    python -m safemap_geo.cli.study                  # everything in turn (about 2.5 h on 2 cores, one job)
    python -m safemap_geo.cli.study --jobs 2         # two stages at a time, one thread each (faster on 2 cores)
    python -m safemap_geo.cli.study --list           # print the commands only
    python -m safemap_geo.cli.study --seeds 0 --override trainer.max_steps=300

Finished stages leave a marker in ``<out>/.done/``, so a rerun skips them (delete the folder to redo them), and
training stages pass ``ckpt_path=last``: an interrupted training resumes.
"""

from __future__ import annotations

import argparse
import os
import shlex
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

from safemap_geo.cli.demo import Stage

__all__ = ["STUDY_ARMS", "StudyStage", "build_study", "main", "run_stages"]

# (model_name, experiment, extra overrides, every seed?)
STUDY_ARMS: tuple[tuple[str, str, tuple[str, ...], bool], ...] = (
    ("baseline+maskaug", "robust_maskaug", (), True),
    ("safemap-image", "robust_safemap", (), True),
    ("safemap-ray", "robust_safemap", ("model.gpvr.sampler=ray",), True),
    ("gpvr-only", "robust_safemap", ("model.dbevc.enabled=false",), False),
    ("dbevc-only", "robust_safemap", ("model.gpvr.enabled=false",), False),
)
REFERENCE_RUN = "runs/reference/baseline"


@dataclass(frozen=True)
class StudyStage:
    """A :class:`~safemap_geo.cli.demo.Stage` with the names of the stages it waits for."""

    stage: Stage
    after: tuple[str, ...] = field(default_factory=tuple)
    skip_if: str | None = None  # a file whose presence means the stage's work is done (it is not run)

    @property
    def name(self) -> str:
        return self.stage.name


def build_study(out: str = "runs/robust", seeds: Sequence[int] = (0, 1), reference: str = REFERENCE_RUN,
                test_size: int = 200) -> list[StudyStage]:
    """The stages: train + evaluate the reference baseline, then train + evaluate every arm and seed."""
    if not seeds:
        raise ValueError("study: need at least one seed")
    if len(set(seeds)) != len(seeds) or any(int(s) < 0 for s in seeds):
        raise ValueError(f"study: seeds must be distinct non-negative integers, got {list(seeds)}")
    # reported on the test split: best.ckpt and every choice of the study are made on val
    common_eval = (f"hydra.run.dir={out}", "split=test", f"data.test_size={test_size}", "eval.num_vis=0")
    everything = "eval.conditions=[full,missing,random,corruption]"
    # an existing reference checkpoint is taken as it is (resuming it would change what the arms start from)
    stages = [
        StudyStage(Stage("train baseline", "safemap_geo.cli.train",
                         ("experiment=reference", f"hydra.run.dir={reference}", "ckpt_path=last"), takes_extra=False),
                   skip_if=f"{reference}/checkpoints/last.ckpt"),
    ]
    stages.append(StudyStage(Stage("evaluate baseline", "safemap_geo.cli.evaluate",
                                   (f"ckpt_path={reference}/checkpoints/last.ckpt", "model_name=baseline", everything,
                                    *common_eval)),
                             after=("train baseline",)))
    init = f"model.init_from={reference}/checkpoints/last.ckpt"
    # seed-major over the main arms (every seed's comparison is complete early), then the one-seed ablations
    runs = [(arm, seed) for seed in seeds for arm in STUDY_ARMS if arm[3]]
    runs += [(arm, seeds[0]) for arm in STUDY_ARMS if not arm[3]]
    for (name, experiment, extra, main_arm), seed in runs:
        run = f"{out}/{name}-s{seed}"
        train = f"train {name} s{seed}"
        stages.append(StudyStage(Stage(train, "safemap_geo.cli.train",
                                       (f"experiment={experiment}", f"model_name={name}", f"seed={seed}", init,
                                        *extra, f"hydra.run.dir={run}", "ckpt_path=last"), takes_extra=True),
                                 after=("train baseline",)))
        conditions = everything if (main_arm and seed == seeds[0]) else "eval.conditions=[full,missing,random]"
        stages.append(StudyStage(Stage(f"evaluate {name} s{seed}", "safemap_geo.cli.evaluate",
                                       (f"ckpt_path={run}/checkpoints/last.ckpt", f"model_name={name}", conditions,
                                        *common_eval)),
                                 after=(train,)))
    return stages


def run_stages(stages: Sequence[StudyStage], extra: Sequence[str] = (), jobs: int = 1,
               markers: str | os.PathLike | None = None) -> int:
    """Run the stages, up to ``jobs`` at a time in dependency order; returns the first failing exit code.

    With ``markers`` (a folder) every stage that succeeds leaves an empty file named after it there, and a
    stage whose file exists is skipped: a rerun of an interrupted study picks up where it stopped (delete the
    folder to redo everything).

    With ``jobs > 1`` each stage gets ``OMP_NUM_THREADS = max(1, cpu_count // jobs)`` so that the stages do not
    oversubscribe the cores (on 2 cores two one-thread jobs beat one two-thread job by about 40%). A failed
    stage stops new stages from starting; the running ones finish.
    """
    if jobs < 1:
        raise ValueError(f"study: --jobs must be >= 1, got {jobs}")
    env = dict(os.environ)
    if jobs > 1:
        env["OMP_NUM_THREADS"] = env["MKL_NUM_THREADS"] = str(max(1, (os.cpu_count() or 1) // jobs))
    pending = list(stages)
    running: dict[str, tuple[subprocess.Popen, float]] = {}
    done: set[str] = set()
    failed = 0
    while pending or running:
        ready = [s for s in pending if all(a in done for a in s.after)] if not failed else []
        while ready and len(running) < jobs:
            s = ready.pop(0)
            pending.remove(s)
            skip = next((f for f in (s.skip_if, _marker(markers, s.name)) if f and os.path.isfile(f)), None)
            if skip:
                print(f"\n=== {s.name}: skipped ({skip} exists)", flush=True)
                done.add(s.name)
                ready = [r for r in pending if all(a in done for a in r.after)]
                continue
            cmd = s.stage.command(extra)
            print(f"\n=== {s.name}: {shlex.join(cmd)}", flush=True)
            running[s.name] = (subprocess.Popen(cmd, env=env), time.perf_counter())
        if not running:
            if failed or pending:  # a failure, or stages waiting on one that failed
                return failed or 1
            break
        time.sleep(0.2)
        for name, (proc, t0) in list(running.items()):
            rc = proc.poll()
            if rc is None:
                continue
            del running[name]
            print(f"=== {name}: {'done' if rc == 0 else f'failed (exit {rc})'} in {time.perf_counter() - t0:.0f} s",
                  flush=True)
            if rc == 0:
                done.add(name)
                marker = _marker(markers, name)
                if marker:
                    os.makedirs(os.path.dirname(marker), exist_ok=True)
                    open(marker, "w").close()
            elif not failed:
                failed = rc
    return failed


def _marker(markers: str | os.PathLike | None, name: str) -> str | None:
    if markers is None:
        return None
    return os.path.join(os.fspath(markers), "".join(c if c.isalnum() or c in "-_+." else "_" for c in name))


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="safemap-study", description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="runs/robust", help="output folder (default runs/robust)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1], help="training seeds (default 0 1)")
    parser.add_argument("--reference", default=REFERENCE_RUN, help=f"the baseline run folder (default {REFERENCE_RUN})")
    parser.add_argument("--test-size", type=int, default=200, help="test scenes per condition (default 200)")
    parser.add_argument("--jobs", type=int, default=1, help="stages run at once (default 1)")
    parser.add_argument("--override", action="append", default=[], help="extra Hydra override for the fine-tunes")
    parser.add_argument("--list", action="store_true", help="print the stage commands and exit")
    args = parser.parse_args(argv)
    try:
        stages = build_study(args.out, args.seeds, args.reference, args.test_size)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.list:
        for s in stages:
            print(f"# {s.name}{' (after ' + ', '.join(s.after) + ')' if s.after else ''}\n"
                  f"{shlex.join(s.stage.command(args.override))}")
        return 0
    rc = run_stages(stages, args.override, args.jobs, markers=os.path.join(args.out, ".done"))
    report = os.path.join(args.out, "report.md")
    if rc == 0 and os.path.isfile(report):
        with open(report) as f:
            print(f"\n{report}:\n\n{f.read()}")
    return rc


if __name__ == "__main__":
    raise SystemExit(main())
