"""Run every benchmark of the project in turn (what `make bench` runs).

Each ``benchmarks/bench_*.py`` exposes ``main(argv=None) -> int`` and runs as a script; this runner starts
each in its own process (so one's threads and caches never skew another's timings), prints its output and
returns non-zero when any benchmark fails or misses its target. Last, ``compare.py`` times this tree side by
side with another revision (``--against``, default the revision the speed work is measured against) and prints
the ratios; ``--against none`` skips it. ``bench_convergence.py`` (learning curves: hours of training) runs
only when named, ``--only convergence``.

    python benchmarks/run_all.py [--quick] [--only NAME ...] [--against REV]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
STUDIES = {"convergence"}  # benchmarks that train for hours; `--only convergence` runs them


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="pass --quick to the benchmarks that take it")
    parser.add_argument(
        "--only", nargs="*", default=None, help="names like geometry, eval, render, model, safemap, compare"
    )
    parser.add_argument(
        "--against", default=None, help="revision for compare.py (default its own; none: skip)"
    )
    args = parser.parse_args(argv)
    scripts = sorted(HERE.glob("bench_*.py"))
    if args.only:
        scripts = [s for s in scripts if s.stem.removeprefix("bench_") in set(args.only)]
    else:  # the learning curves are a study of hours: run when named
        scripts = [s for s in scripts if s.stem.removeprefix("bench_") not in STUDIES]
    runs = [(s, ["--quick"] if args.quick else []) for s in scripts]
    if (args.against or "").lower() != "none" and (not args.only or "compare" in args.only):
        runs.append(
            (
                HERE / "compare.py",
                (["--quick"] if args.quick else []) + (["--against", args.against] if args.against else []),
            )
        )
    failures = []
    for script, extra in runs:
        cmd = [sys.executable, str(script), *extra]
        print(f"\n=== {script.name} ===", flush=True)
        t0 = time.perf_counter()
        rc = subprocess.call(cmd)
        print(f"--- {script.name}: exit {rc} in {time.perf_counter() - t0:.1f} s", flush=True)
        if rc != 0:
            failures.append(script.name)
    print(
        "\nbenchmarks failed or missed a target: " + ", ".join(failures)
        if failures
        else "\nall benchmarks passed"
    )
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
