"""Size of one run's per-scene CSV (eval/scene_csv.py) against its .npz match file, on synthetic match records
shaped like a study evaluation: S scenes x K predictions per scene (top_k) x C conditions, 3 classes, the
three Chamfer thresholds. Real score and TP patterns differ, so real sizes differ: the command the results
report names measures a real run (``safemap-rebuild-tables --export``, then ``du``).

    python benchmarks/scene_csv_size.py --scenes 200 --conditions 20 --top-k 50
"""

from __future__ import annotations

import argparse
import gzip
import tempfile
from pathlib import Path

import numpy as np

from safemap_geo.eval.bootstrap import weighted_map, write_match_file
from safemap_geo.eval.scene_csv import read_predictions_csv, records_to_csv


def synthetic_record(rng: np.random.Generator, scenes: int, top_k: int, gt_per_scene: int) -> dict:
    """Per scene ``gt_per_scene`` confident predictions that mostly match and ``top_k - gt_per_scene``
    unconfident ones that rarely do (at most one TP per GT instance)."""
    labels = rng.integers(0, 3, size=(scenes, top_k))
    good = np.arange(top_k) < gt_per_scene
    logits = np.where(good, rng.normal(1.5, 1.0, (scenes, top_k)), rng.normal(-3.0, 1.5, (scenes, top_k)))
    p = np.where(good, 1.0, 0.02)[None] * np.array([0.6, 0.8, 0.9])[:, None, None]
    tp = rng.random((3, scenes, top_k)) < p
    tp = np.maximum.accumulate(tp, axis=0)  # a TP at a threshold is one at every looser threshold
    gt = np.stack([(tp[-1] & (labels == c)).sum(1) for c in range(3)], axis=1)
    return {
        "sample": np.repeat(np.arange(scenes), top_k),
        "labels": labels.reshape(-1),
        "scores": (1 / (1 + np.exp(-logits))).astype(np.float32).reshape(-1),
        "tp": tp.reshape(3, -1),
        "gt_counts": gt,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=200)
    parser.add_argument("--conditions", type=int, default=20)
    parser.add_argument("--top-k", type=int, default=50)
    parser.add_argument("--gt", type=int, default=12, help="GT instances per scene")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    records = {
        f"c{i}": synthetic_record(rng, args.scenes, args.top_k, args.gt) for i in range(args.conditions)
    }
    gt = np.maximum(np.max([r["gt_counts"] for r in records.values()], axis=0), args.gt // 3)
    for r in records.values():  # one scene set: the same GT counts under every condition
        r["gt_counts"] = gt
    text = records_to_csv(records)
    with tempfile.TemporaryDirectory() as tmp:
        npz = write_match_file(Path(tmp) / "m.npz", records, list(range(args.scenes))).stat().st_size
    ones = np.ones(args.scenes)
    back = read_predictions_csv(text, records["c0"]["gt_counts"], list(records))
    err = max(abs(weighted_map(back[c], ones)[0] - weighted_map(records[c], ones)[0]) for c in records)
    rows = len(text.splitlines()) - 1
    total = args.scenes * args.top_k * args.conditions
    print(f"predictions {total}, CSV rows kept {rows} ({100 * rows / total:.1f} %)")
    stored = len(gzip.compress(text.encode(), mtime=0))  # what write_scene_folder commits
    print(
        f"CSV {len(text.encode()) / 1e6:.2f} MB, stored (gzip) {stored / 1e6:.2f} MB, npz {npz / 1e6:.2f} MB"
    )
    print(f"max |mAP CSV - npz| {err:.1e}")
    bare = "\n".join(",".join(f[:3] + f[4:]) for f in (line.split(",") for line in text.splitlines()))
    print(f"for comparison (not used): without the score column {len(bare) / 1e6:.2f} MB")


if __name__ == "__main__":
    main()
