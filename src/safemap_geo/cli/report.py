"""``safemap-report DIR``: gather every ``report.json`` under DIR (a sweep) into one table and plots.

Examples::

    safemap-report runs/train/multirun/2025-01-01_00-00-00      # writes DIR/summary.{md,csv} + PNGs
    safemap-report runs/demo --out runs/demo/summary

Rows are the union of all reports' ``results`` rows, labelled with their run folder; a ``report.json`` that is
not valid JSON, or has no ``results`` list, is an error naming the file.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

__all__ = ["main", "report"]


def report(directory: str | Path, out: str | Path | None = None) -> Path:
    """Gather the reports under ``directory`` into ``out`` (default ``directory``); returns the markdown
    path."""
    from safemap_geo.lit.reporting import gather_directory

    directory = Path(directory)
    if not directory.is_dir():
        raise ValueError(f"safemap-report: {directory} is not a directory")
    return gather_directory(directory, Path(out) if out is not None else directory)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="safemap-report", description=__doc__.splitlines()[0])
    parser.add_argument("directory", help="a sweep (or any) directory holding run folders with report.json")
    parser.add_argument("--out", default=None, help="output folder (default: the directory itself)")
    args = parser.parse_args(argv)
    try:
        md = report(args.directory, args.out)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(md.read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
