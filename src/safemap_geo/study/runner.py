"""Stages of the demo and of a study, each a console command run in a subprocess (the same code path as typing
it), and the runner that runs them: in dependency order, several at once, resumable from markers, with each
ended process's cost recorded (:mod:`~safemap_geo.study.ledger`)."""

from __future__ import annotations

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

from safemap_geo.lit.training import EXIT_SIGTERM
from safemap_geo.study.ledger import marker_path, record_cost

__all__ = ["Stage", "StudyStage", "run_stages"]


@dataclass(frozen=True)
class Stage:
    """One step: ``python -m <module> <overrides...>``.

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


@dataclass(frozen=True)
class StudyStage:
    """A :class:`Stage` with the names of the stages it waits for and the torch thread count it runs with
    (None: the environment's)."""

    stage: Stage
    after: tuple[str, ...] = field(default_factory=tuple)
    threads: int | None = None

    @property
    def name(self) -> str:
        return self.stage.name


def _children_cpu_s() -> float:
    """User + system CPU seconds of this process's ended and reaped children (and theirs)."""
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


class _Runner:
    """The state of one :func:`run_stages` call."""

    def __init__(self, stages, extra, jobs, markers, ledger) -> None:
        self.pending = list(stages)
        self.extra, self.jobs, self.markers, self.ledger = extra, jobs, markers, ledger
        self.running: dict[str, tuple[subprocess.Popen, float, float, int | None]] = {}
        self.done: set[str] = set()
        self.failed = 0
        self.stopping = False
        self.signalled: set[str] = set()

    def ready(self) -> list[StudyStage]:
        return [s for s in self.pending if all(a in self.done for a in s.after)]

    def forward_sigterm(self) -> None:
        if not self.signalled:
            print("\n=== SIGTERM: stopping the running stages; run the same command to resume", flush=True)
        for name, (proc, *_) in self.running.items():
            # not reaped yet, so the pid is still this child's (os.kill, not send_signal, which could reap it
            # outside the CPU-time bracket of `reap`); a training writes last.ckpt
            if name not in self.signalled and proc.returncode is None:
                os.kill(proc.pid, signal.SIGTERM)
            self.signalled.add(name)

    def start_ready(self) -> None:
        """Start the stages whose dependencies are done, up to ``jobs`` running; skip those with a marker."""
        ready = [] if self.failed or self.stopping else self.ready()
        while ready and len(self.running) < self.jobs:
            s = ready.pop(0)
            self.pending.remove(s)
            skip = marker_path(self.markers, s.name)
            if skip and os.path.isfile(skip):
                print(f"\n=== {s.name}: skipped ({skip} exists)", flush=True)
                self.done.add(s.name)
                ready = self.ready()
                continue
            cmd = s.stage.command(self.extra)
            print(f"\n=== {s.name}: {shlex.join(cmd)}", flush=True)
            env = dict(os.environ)
            if s.threads is not None:
                env["OMP_NUM_THREADS"] = env["MKL_NUM_THREADS"] = str(s.threads)
            self.running[s.name] = (
                subprocess.Popen(cmd, env=env),
                time.perf_counter(),
                time.time(),
                s.threads,
            )

    def reap(self) -> None:
        """Collect the stages that ended: their cost record, their marker, the first failure."""
        for name, (proc, t0, started, threads) in list(self.running.items()):
            cpu0 = _children_cpu_s()
            rc = proc.poll()  # reaps the process when it has ended: the CPU counter then holds it
            if rc is None:
                continue
            del self.running[name]
            wall = time.perf_counter() - t0
            if self.ledger is not None:
                try:
                    record_cost(self.ledger, name, started, wall, _children_cpu_s() - cpu0, threads, rc)
                except OSError as exc:  # a lost record must not stop the stages still running
                    print(f"=== {name}: cost record not written ({exc})", flush=True)
            print(f"=== {name}: {'done' if rc == 0 else f'failed (exit {rc})'} in {wall:.0f} s", flush=True)
            if rc == 0:
                self.done.add(name)
                marker = marker_path(self.markers, name)
                if marker:
                    os.makedirs(os.path.dirname(marker), exist_ok=True)
                    open(marker, "w").close()
            elif not self.failed and not self.stopping:
                self.failed = rc

    def loop(self) -> int:
        while self.pending or self.running:
            if self.stopping:
                self.forward_sigterm()
            self.start_ready()
            if not self.running:
                if self.stopping:
                    return EXIT_SIGTERM
                if self.failed or self.pending:  # a failure, or stages waiting on one that failed
                    return self.failed or 1
                break
            time.sleep(0.2)
            self.reap()
        return EXIT_SIGTERM if self.stopping else self.failed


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
    is recorded in its ``cost.json`` (:func:`~safemap_geo.study.ledger.record_cost`).

    Each stage with a ``threads`` count runs with ``OMP_NUM_THREADS`` / ``MKL_NUM_THREADS`` set to it,
    whatever ``jobs`` and the machine's cores: ``jobs`` decides how fast a study runs, never what it computes
    (on 2 cores two one-thread jobs beat one two-thread job by about 40%). A failed stage stops new stages
    from starting; the running ones finish. SIGTERM (to the runner, or to its process group) does the same:
    the running stages get it (a training writes ``last.ckpt``), their ends are recorded, and the runner
    returns 143 (128 + SIGTERM).
    """
    if jobs < 1:
        raise ValueError(f"study: --jobs must be >= 1, got {jobs}")
    runner = _Runner(stages, extra, jobs, markers, ledger)

    def on_sigterm(signum, frame):  # only a flag: the loop acts on it (printing here could re-enter)
        runner.stopping = True

    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, on_sigterm) if main_thread else None
    try:
        return runner.loop()
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, previous)
