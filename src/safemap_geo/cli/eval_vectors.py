"""safemap-eval-vectors: MapTR's Chamfer AP of a predictions JSON against a ground-truth JSON.

    safemap-eval-vectors PRED.json GT.json [--out report.json] [--thresholds 0.5 1.0 1.5]
                         [--classes divider ped_crossing boundary] [--model NAME] [--condition full]

Prints the per-class AP table. Samples are paired by ``token`` when every sample of both files has one, else
by position. ``--out`` writes ``{"results": [row], "summary": ..., "metrics": ...}`` (readable by
``safemap_geo.eval.report.load_report``). The file schema is in ``docs/eval.md``. Exit status 2 on malformed
input, with a message naming the file and sample.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from safemap_geo.eval.chamfer_ap import DEFAULT_THRESHOLDS, evaluate
from safemap_geo.eval.io import pack_samples
from safemap_geo.eval.report import format_metrics, parse_condition, summarize, write_json_atomic
from safemap_geo.eval.vector_files import align_samples, load_samples


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="safemap-eval-vectors", description=__doc__.splitlines()[0])
    parser.add_argument("pred", type=Path, help="predictions JSON (samples with pts, labels, scores)")
    parser.add_argument("gt", type=Path, help="ground-truth JSON (samples with pts, labels)")
    parser.add_argument("--out", type=Path, default=None, help="write the result row and metrics as JSON")
    parser.add_argument("--thresholds", type=float, nargs="+", default=list(DEFAULT_THRESHOLDS), metavar="M")
    parser.add_argument("--classes", nargs="+", default=None, help="class names (default: the files')")
    parser.add_argument("--model", default=None, help="model name of the result row (default: PRED's stem)")
    parser.add_argument("--condition", default="full", help="condition of the result row (default: full)")
    parser.add_argument("--gate", choices=("fast", "geos"), default="fast", help=argparse.SUPPRESS)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        parse_condition(args.condition)
        preds, pred_classes = load_samples(args.pred, args.classes)
        gts, gt_classes = load_samples(args.gt, args.classes)
        if pred_classes != gt_classes:
            raise ValueError(
                f"class names differ: {args.pred} has {list(pred_classes)}, {args.gt} has {list(gt_classes)}"
            )
        for path, samples, kind in ((args.pred, preds, "predictions"), (args.gt, gts, "ground_truth")):
            try:  # validate in file order, so that messages give the file's sample index
                pack_samples(samples, len(gt_classes), kind)
            except ValueError as exc:
                raise ValueError(f"{path}: {exc}") from None
        preds = align_samples(preds, gts)
        result = evaluate(preds, gts, gt_classes, args.thresholds, gate=args.gate)
    except (OSError, ValueError) as exc:
        print(f"safemap-eval-vectors: error: {exc}", file=sys.stderr)
        return 2
    print(f"{args.pred} vs {args.gt}: {len(gts)} samples")
    print(format_metrics(result))
    if args.out is not None:
        row = {
            "model": args.model or args.pred.stem,
            "condition": args.condition,
            "mAP": result["mAP"],
            "AP": result["AP"],
        }
        write_json_atomic(args.out, {"results": [row], "summary": summarize([row]), "metrics": result})
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
