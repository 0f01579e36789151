"""``safemap-rebuild-tables``: rebuild the results tables of the README and docs/results from the committed
per-scene results, or export a study's per-scene results.

Examples::

    safemap-rebuild-tables                           # README.md and docs/results/*.md, in place
    safemap-rebuild-tables --check                   # exit 1 when a table differs from its data
    safemap-rebuild-tables --export runs/decisive --to docs/results/scenes/decisive

A rebuilt table sits between ``<!-- rebuilt: <kind> data=<folder> ... -->`` and ``<!-- /rebuilt -->``
(:mod:`safemap_geo.study.rebuild`); the per-scene folders are :mod:`safemap_geo.eval.scene_csv` folders.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from safemap_geo.cli.errors import user_errors

__all__ = ["main"]

PROG = "safemap-rebuild-tables"


def main(argv: Sequence[str] | None = None) -> int:
    from safemap_geo.study.rebuild import export_study, rebuild_file

    parser = argparse.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    parser.add_argument("files", nargs="*", help="markdown files (default: README.md, docs/results/*.md)")
    parser.add_argument("--check", action="store_true", help="write nothing; exit 1 if a table is stale")
    parser.add_argument("--export", metavar="OUT", help="a study output holding matches_*.npz")
    parser.add_argument("--to", metavar="FOLDER", help="the per-scene folder --export writes")
    parser.add_argument(
        "--models", nargs="*", help="with --export: only these models (the folder's other runs stay listed)"
    )
    args = parser.parse_args(argv)
    with user_errors(PROG):
        if args.export:
            if not args.to:
                raise ValueError("--export needs --to FOLDER")
            for path in export_study(args.export, args.to, args.models):
                print(path)
            return 0
        files = [Path(f) for f in args.files] or [
            Path("README.md"),
            *sorted(Path("docs/results").glob("*.md")),
        ]
        missing = [str(f) for f in files if not f.is_file()]
        if missing:
            raise ValueError(f"no such file: {', '.join(missing)}")
        stale = [f for f in files if rebuild_file(f, check=args.check)]
        for f in stale:
            print(f"{'stale' if args.check else 'rebuilt'}: {f}")
        return 1 if args.check and stale else 0


if __name__ == "__main__":
    raise SystemExit(main())
