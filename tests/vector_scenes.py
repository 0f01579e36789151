"""Shared test helpers: small vector data sets (polylines, labels, scores) for the evaluator's tests."""

from __future__ import annotations

import numpy as np


def line(x0, y0, x1, y1):
    return np.array([[x0, y0], [x1, y1]], dtype=float)


def pred(pts, labels, scores):
    return {"pts": list(pts), "labels": list(labels), "scores": list(scores)}


def gt(pts, labels):
    return {"pts": list(pts), "labels": list(labels)}


def random_scene(seed: int, num_samples: int = 3):
    """Small random data set: GT polylines, noisy copies of them (some mislabelled), random extras."""
    rng = np.random.default_rng(seed)
    preds, gts = [], []
    for _ in range(num_samples):
        k = int(rng.integers(0, 5))
        g_pts = [np.cumsum(rng.normal(0, 3, size=(int(rng.integers(2, 7)), 2)), axis=0) for _ in range(k)]
        g_lab = rng.integers(0, 3, size=k)
        p_pts, p_lab = [], []
        for p, lab in zip(g_pts, g_lab):
            for _ in range(int(rng.integers(0, 3))):
                p_pts.append(p + rng.normal(0, rng.choice([0.05, 0.4, 1.0]), size=p.shape))
                p_lab.append(lab if rng.random() < 0.8 else rng.integers(0, 3))
        for _ in range(int(rng.integers(0, 3))):
            p_pts.append(rng.uniform(-8, 8, size=(int(rng.integers(2, 6)), 2)))
            p_lab.append(rng.integers(0, 3))
        scores = rng.permutation(len(p_pts)) / max(len(p_pts), 1) + rng.uniform(0, 1e-3, len(p_pts))
        preds.append(pred(p_pts, p_lab, scores))
        gts.append(gt(g_pts, g_lab))
    return preds, gts
