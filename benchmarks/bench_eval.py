"""Benchmark: the vectorized Chamfer-AP evaluator against a straightforward per-pair, per-point version.

Synthetic data set: N samples of ~10 GT polylines (dividers and boundaries with 2..40 vertices, closed
5-point ped crossings) and 50 predictions of 20 points each (noisy copies of the GT, noisier duplicates,
random lines), 3 classes, in MapTR's 60 m x 30 m window. Both implementations must give the same APs (to
1e-6); the project's evaluator should be >= 10x faster.

    python benchmarks/bench_eval.py [--samples N] [--quick] [--seed S]

Prints wall-clock and CPU seconds (best of --repeat runs for the vectorized evaluator, one naive run). Exit
status: 1 when the APs differ by more than 1e-6 or (full run only) the CPU-time speed-up is below 10x (CPU
time, because other processes on a shared machine stretch wall time unevenly; both are single-threaded).
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
from scipy.spatial.distance import cdist
from shapely.geometry import LineString
from shapely.strtree import STRtree

from safemap_geo.eval.chamfer_ap import evaluate

CLASSES = ("divider", "ped_crossing", "boundary")
THRESHOLDS = (0.5, 1.0, 1.5)
TARGET_SPEEDUP = 10.0
TOLERANCE = 1e-6

# --------------------------------------------------------------------------------------------- data set


def _road_line(rng: np.random.Generator, num_vertices: int) -> np.ndarray:
    """A gently curving polyline of ``num_vertices`` vertices, mostly along ego x, in the map window."""
    start = rng.uniform([-30.0, -15.0], [30.0, 15.0])
    heading = rng.normal(0.0, 0.4) + rng.choice([0.0, np.pi])
    length = rng.uniform(8.0, 60.0)
    s = np.linspace(0.0, length, num_vertices)
    angle = heading + rng.normal(0.0, 0.02) * s
    steps = np.stack([np.cos(angle), np.sin(angle)], axis=1) * np.diff(s, prepend=0.0)[:, None]
    return start + np.cumsum(steps, axis=0)


def _crossing(rng: np.random.Generator) -> np.ndarray:
    """A closed, rotated rectangle (5 points, first == last)."""
    w, h = rng.uniform(3.0, 6.0), rng.uniform(6.0, 14.0)
    a = rng.uniform(-0.3, 0.3) + rng.choice([0.0, np.pi / 2])
    corners = np.array([[-w, -h], [w, -h], [w, h], [-w, h], [-w, -h]]) / 2
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    return corners @ rot.T + rng.uniform([-25.0, -12.0], [25.0, 12.0])


def _resample_linear(pts: np.ndarray, num: int) -> np.ndarray:
    """Even arc-length resampling with np.interp (the data generator's, not the evaluator's)."""
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    t = np.linspace(0.0, cum[-1], num)
    return np.stack([np.interp(t, cum, pts[:, 0]), np.interp(t, cum, pts[:, 1])], axis=1)


def _noisy_copy(rng: np.random.Generator, pts: np.ndarray, sigma: float, offset: float) -> np.ndarray:
    line = _resample_linear(pts, 60)
    lo, hi = rng.integers(0, 8), 60 - rng.integers(0, 8)
    line = _resample_linear(line[lo:hi], 20)
    return line + rng.normal(0.0, offset, size=2) + rng.normal(0.0, sigma, size=line.shape)


def make_dataset(num_samples: int, seed: int = 0, num_gt: int = 10, num_pred: int = 50):
    """(predictions, ground_truth) lists of per-sample dicts in ``evaluate``'s format."""
    rng = np.random.default_rng(seed)
    predictions, ground_truth = [], []
    for _ in range(num_samples):
        labels = rng.choice(3, size=num_gt, p=[0.4, 0.2, 0.4])
        gt = [_crossing(rng) if c == 1 else _road_line(rng, int(rng.integers(2, 41))) for c in labels]
        pts, lab, score = [], [], []
        for line, c in zip(gt, labels):
            if rng.random() < 0.9:  # a good detection
                pts.append(_noisy_copy(rng, line, rng.uniform(0.05, 0.5), 0.3))
                lab.append(c if rng.random() < 0.95 else rng.integers(3))
                score.append(rng.uniform(0.5, 1.0))
            for _ in range(rng.poisson(1.0)):  # duplicates
                pts.append(_noisy_copy(rng, line, rng.uniform(0.3, 1.5), 1.0))
                lab.append(c)
                score.append(rng.uniform(0.1, 0.6))
        while len(pts) < num_pred:  # junk
            pts.append(_road_line(rng, 20) + rng.normal(0.0, 0.2, size=(20, 2)))
            lab.append(rng.integers(3))
            score.append(rng.uniform(0.0, 0.4))
        predictions.append(
            {
                "pts": np.stack(pts[:num_pred]),
                "labels": np.array(lab[:num_pred]),
                "scores": np.array(score[:num_pred]),
            }
        )
        ground_truth.append({"pts": gt, "labels": labels})
    return predictions, ground_truth


# ------------------------------------------------------------------------------------ the naive version


def _naive_resample(pts, num=100):
    line = LineString(pts)
    return np.array([line.interpolate(d).coords[0] for d in np.linspace(0.0, line.length, num)])


def _naive_score_matrix(pred_lines, gt_lines, width=2.0):
    matrix = np.full((len(pred_lines), len(gt_lines)), -100.0)
    pred_buf = [LineString(p).buffer(width, cap_style="flat", join_style="mitre") for p in pred_lines]
    gt_buf = [LineString(g).buffer(width, cap_style="flat", join_style="mitre") for g in gt_lines]
    tree = STRtree(pred_buf)
    for j, g in enumerate(gt_buf):
        for i in tree.query(g):
            if pred_buf[i].intersects(g):
                d = cdist(pred_lines[i], gt_lines[j], "euclidean")
                matrix[i, j] = -(d.min(axis=1).mean() + d.min(axis=0).mean()) / 2
    return matrix


def _naive_tpfp(matrix, scores, threshold):
    tp = np.zeros(len(scores), dtype=bool)
    if matrix.shape[1] == 0:
        return tp
    best, arg = matrix.max(axis=1), matrix.argmax(axis=1)
    taken = np.zeros(matrix.shape[1], dtype=bool)
    for i in np.argsort(-scores, kind="stable"):
        if best[i] >= -threshold and not taken[arg[i]]:
            taken[arg[i]] = True
            tp[i] = True
    return tp


def _naive_ap(tp, num_gts):
    eps = np.finfo(np.float32).eps
    tp_c, fp_c = np.cumsum(tp), np.cumsum(~tp)
    rec = np.concatenate([[0.0], tp_c / max(num_gts, eps), [1.0]])
    prec = np.concatenate([[0.0], tp_c / np.maximum(tp_c + fp_c, eps), [0.0]])
    for i in range(len(prec) - 1, 0, -1):
        prec[i - 1] = max(prec[i - 1], prec[i])
    return sum((rec[i + 1] - rec[i]) * prec[i + 1] for i in range(len(rec) - 1) if rec[i + 1] != rec[i])


def naive_evaluate(predictions, ground_truth, class_names=CLASSES, thresholds=THRESHOLDS):
    """MapTR's protocol written out per pair and per point: {class: {threshold: AP}} and mAP."""
    ap_thr = {}
    for c, name in enumerate(class_names):
        tps = {t: [] for t in thresholds}
        scores, num_gts = [], 0
        for pred, gt in zip(predictions, ground_truth):
            keep = [k for k, p in enumerate(pred["pts"]) if pred["labels"][k] == c and len(p) >= 2]
            pred_lines = [_naive_resample(pred["pts"][k]) for k in keep]
            pred_scores = np.array([pred["scores"][k] for k in keep], dtype=float)
            gt_lines = [_naive_resample(g) for g, lab in zip(gt["pts"], gt["labels"]) if lab == c]
            num_gts += len(gt_lines)
            matrix = _naive_score_matrix(pred_lines, gt_lines)
            for t in thresholds:
                tps[t].append(_naive_tpfp(matrix, pred_scores, t))
            scores.append(pred_scores)
        order = np.argsort(-np.concatenate(scores), kind="stable")
        ap_thr[name] = {t: _naive_ap(np.concatenate(tps[t])[order], num_gts) for t in thresholds}
    evaluated = [
        n
        for n in class_names
        if any(lab == class_names.index(n) for g in ground_truth for lab in g["labels"])
    ]
    m_ap = float(np.mean([np.mean(list(ap_thr[n].values())) for n in evaluated])) if evaluated else 0.0
    return {"AP_thr": ap_thr, "mAP": m_ap}


# ------------------------------------------------------------------------------------------------- main


def _max_diff(a, b):
    diffs = [abs(a["AP_thr"][n][t] - b["AP_thr"][n][t]) for n in CLASSES for t in THRESHOLDS]
    return max(diffs + [abs(a["mAP"] - b["mAP"])])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=1000)
    parser.add_argument(
        "--quick", action="store_true", help="100 samples; the speed-up target is not enforced"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeat", type=int, default=3, help="runs of the vectorized evaluator (best kept)")
    args = parser.parse_args(argv)
    n = 100 if args.quick else args.samples
    predictions, ground_truth = make_dataset(n, args.seed)
    num_gt = sum(len(g["labels"]) for g in ground_truth)
    num_pred = sum(len(p["labels"]) for p in predictions)
    print(f"{n} samples, {num_gt} GT and {num_pred} predictions, classes {CLASSES}, thresholds {THRESHOLDS}")

    def timed(fn, repeat):
        best_wall, best_cpu, result = np.inf, np.inf, None
        for _ in range(max(1, repeat)):
            w0, c0 = time.perf_counter(), time.process_time()
            result = fn()
            best_wall = min(best_wall, time.perf_counter() - w0)
            best_cpu = min(best_cpu, time.process_time() - c0)
        return best_wall, best_cpu, result

    rows = []
    for gate in ("fast", "geos"):
        run = lambda gate=gate: evaluate(predictions, ground_truth, CLASSES, THRESHOLDS, gate=gate)  # noqa: E731
        rows.append((f"safemap_geo evaluate(gate={gate!r})", *timed(run, args.repeat)))
    rows.append(("naive per-pair / per-point", *timed(lambda: naive_evaluate(predictions, ground_truth), 1)))
    _, naive_wall, naive_cpu, reference = rows[-1][0], *rows[-1][1:]

    print(
        f"\n| {'implementation':<36} | {'seconds':>8} | {'CPU s':>8} | {'samples/s':>9} | {'speed-up':>8} "
        f"| {'(CPU)':>7} | {'max |AP diff|':>13} |"
    )
    print(f"|{'-' * 38}|{'-' * 10}|{'-' * 10}|{'-' * 11}|{'-' * 10}|{'-' * 9}|{'-' * 15}|")
    worst = 0.0
    for name, wall, cpu, res in rows:
        diff = _max_diff(res, reference)
        worst = max(worst, diff)
        print(
            f"| {name:<36} | {wall:8.3f} | {cpu:8.3f} | {n / wall:9.1f} | {naive_wall / wall:7.1f}x "
            f"| {naive_cpu / cpu:6.1f}x | {diff:13.2e} |"
        )
    fast = rows[0][3]
    print(f"\nmAP {fast['mAP']:.4f}; AP " + ", ".join(f"{k} {v:.4f}" for k, v in fast["AP"].items()))
    # the target is checked on CPU time: other processes on a shared machine stretch wall time unevenly
    speedup = naive_cpu / rows[0][2]
    ok = worst <= TOLERANCE
    if not ok:
        print(f"FAIL: APs differ by {worst:.2e} > {TOLERANCE:.0e}")
    if speedup < TARGET_SPEEDUP:
        print(
            f"{'FAIL' if not args.quick else 'note'}: CPU-time speed-up {speedup:.1f}x < "
            f"{TARGET_SPEEDUP:.0f}x"
        )
        ok = ok and args.quick
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
