"""Scene bootstrap of Chamfer AP: how much a score, or a difference between models, depends on the scenes.

A benchmark scores a fixed, finite set of scenes, and a different draw of scenes gives a different mAP. The
bootstrap estimates that sampling error by rescoring the data set with its scenes drawn again with
replacement.

MapTR's matching is per sample. Whether a prediction is a true positive at a threshold depends only on the
predictions and GT of its own sample (:mod:`~safemap_geo.eval.chamfer_ap`, step 4). Drawing the scenes again
therefore leaves every prediction's TP flags unchanged. A resampled data set's AP is the AP of the same ranked
predictions, each counted as many times as its scene was drawn, with the GT counted the same way.
:func:`weighted_map` computes it from the ``matches`` record of ``evaluate(..., return_matches=True)``. So
one matching pass gives any number of replicates, each at the cost of weighted cumulative sums. With
every weight 1 it reproduces ``evaluate``'s mAP exactly.

**Paired.** Two models scored on the same scenes are resampled with the same draws
(:func:`paired_scene_bootstrap`). The scene difficulty they share cancels, and the interval measures how much
their *difference* would move on other scenes. Over several training seeds scored on one scene set, every
replicate applies one draw to every seed. The interval is for the seed-mean difference on other scenes; the
spread over seeds is a separate error.

Conventions: mAP values are fractions; intervals are percentile intervals of the replicates.
"""

from __future__ import annotations

import io
import json
import zipfile
import zlib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from safemap_geo.utils.io import atomic_write_bytes

__all__ = [
    "MATCH_KEYS",
    "check_matches",
    "match_file_name",
    "num_scenes",
    "paired_replicates",
    "paired_scene_bootstrap",
    "read_match_file",
    "scene_weights",
    "weighted_map",
    "write_match_file",
]

MATCH_KEYS = ("sample", "labels", "scores", "tp", "gt_counts")
_CHUNK = 256  # replicates per block: bounds memory at about 256 x TPs-per-class float64


def check_matches(matches: Mapping[str, Any], what: str = "matches") -> dict[str, np.ndarray]:
    """Validate a match record and return its arrays (see ``chamfer_ap.evaluate(return_matches=True)``).

    Raises:
        ValueError: a key is missing or the shapes disagree (the message names ``what``).
    """
    missing = [k for k in MATCH_KEYS if k not in matches]
    if missing:
        raise ValueError(f"{what}: not a match record, missing {missing}")
    m = {k: np.asarray(matches[k]) for k in MATCH_KEYS}
    n = m["sample"].shape[0] if m["sample"].ndim == 1 else -1
    if n < 0 or m["tp"].ndim != 2 or m["tp"].shape[1] != n or m["labels"].shape != (n,):
        raise ValueError(
            f"{what}: need sample/labels/scores (N,) and tp (T, N); got {m['sample'].shape}, "
            f"{m['labels'].shape}, {m['scores'].shape}, {m['tp'].shape}"
        )
    if m["scores"].shape != (n,):
        raise ValueError(f"{what}: scores must be ({n},), got {m['scores'].shape}")
    for key in ("sample", "labels", "gt_counts"):
        if m[key].size and not np.issubdtype(m[key].dtype, np.integer):
            raise ValueError(f"{what}: {key} must be integers, got {m[key].dtype}")
    if m["gt_counts"].ndim != 2 or (m["gt_counts"].size and m["gt_counts"].min() < 0):
        raise ValueError(
            f"{what}: gt_counts must be non-negative (samples, classes), got {m['gt_counts'].shape}"
        )
    s, c = m["gt_counts"].shape
    if n and (
        m["sample"].min() < 0 or m["sample"].max() >= s or m["labels"].min() < 0 or m["labels"].max() >= c
    ):
        raise ValueError(
            f"{what}: a prediction's sample or label lies outside gt_counts {m['gt_counts'].shape}"
        )
    if not np.all(np.isfinite(m["scores"].astype(np.float64))):
        raise ValueError(f"{what}: scores hold NaN or inf")
    m["tp"] = m["tp"].astype(bool)
    group = m["sample"].astype(np.int64) * c + m["labels"]
    for t in m["tp"]:  # a GT instance is matched at most once
        if np.any(np.bincount(group[t], minlength=s * c) > m["gt_counts"].reshape(-1)):
            raise ValueError(f"{what}: a sample and class has more true positives than GT instances")
    return m


def scene_weights(
    num_samples: int, replicates: int, seed: int = 0, groups: Sequence[Any] | np.ndarray | None = None
) -> np.ndarray:
    """How often each sample is drawn in each replicate: the scenes are drawn with replacement.

    Args:
        num_samples: S.
        replicates: B.
        seed: seed of ``numpy.random.default_rng``.
        groups: (S,) the scene of each sample (any labels), so that correlated samples (the key frames of
            one nuScenes / AV2 scene) are drawn together; None: every sample is its own scene.

    Returns:
        (B, S) int64: in each row G scenes are drawn from the G scenes, and every sample counts as often as
        its scene was drawn.
    """
    if num_samples < 1 or replicates < 1:
        raise ValueError(
            f"scene_weights: need num_samples >= 1 and replicates >= 1, got {num_samples}, {replicates}"
        )
    if groups is None:
        inverse = np.arange(num_samples)
    else:
        labels = np.asarray(groups)
        if labels.shape != (num_samples,):
            raise ValueError(f"scene_weights: groups must be ({num_samples},), got {labels.shape}")
        inverse = np.unique(labels, return_inverse=True)[1].reshape(-1)
    g = int(inverse.max()) + 1
    rng = np.random.default_rng(seed)
    return rng.multinomial(g, np.full(g, 1.0 / g), size=replicates)[:, inverse]


def _weighted_ap(
    tp_ranked: np.ndarray, samples: np.ndarray, w: np.ndarray, num_gts: np.ndarray
) -> np.ndarray:
    """VOC 'area' AP per row of sample weights.

    Args:
        tp_ranked: (D,) bool TP flags in descending confidence.
        samples: (D,) the sample of each ranked prediction.
        w: (B, S) sample weights.
        num_gts: (B,) the weighted GT count.

    Returns:
        (B,) APs: ``matching.ap_from_tp``'s arithmetic with counts replaced by weights. Recall changes only
        at true positives, and precision only falls between them. So the area is the sum over TPs of
        (weight / GT) x (the best precision at or after it), and only the TPs' running counts are needed.
    """
    eps = np.finfo(np.float32).eps
    at = np.flatnonzero(tp_ranked)  # ranks of the TPs
    if at.size == 0:
        return np.zeros(w.shape[0])
    step = w[:, samples[at]]  # (B, T) weight of each TP
    tp_cum = np.cumsum(step, axis=1)
    fp_w = w[:, samples[~tp_ranked]]  # (B, F) weight of each FP, in rank order
    fp_cum = np.concatenate([np.zeros((w.shape[0], 1)), np.cumsum(fp_w, axis=1)], axis=1)
    fp_cum = fp_cum[:, at - np.arange(at.size)]  # the FPs ranked before each TP
    precision = tp_cum / np.maximum(tp_cum + fp_cum, eps)
    envelope = np.flip(np.maximum.accumulate(np.flip(precision, axis=1), axis=1), axis=1)
    return np.sum(step * envelope, axis=1) / np.maximum(num_gts, eps)


def weighted_map(matches: Mapping[str, Any], weights: np.ndarray) -> np.ndarray:
    """mAP of a data set whose samples count ``weights`` times each.

    Args:
        matches: a match record (``chamfer_ap.evaluate(..., return_matches=True)["matches"]``).
        weights: (S,) or (B, S) non-negative sample weights (e.g. :func:`scene_weights`).

    Returns:
        (B,) mAP fractions (a float array of one for (S,) weights): per class the mean AP over thresholds, and
        the mean over the classes with GT under the weights (0 when none has). Each weight-1 row gives
        ``evaluate``'s mAP. Integer weights give the mAP of the data set with each sample repeated that often,
        to rounding, when no two predictions of a sample tie in score. A tie inside a sample is ranked as
        one block of its copies, where ``evaluate`` on a repeated list would interleave the copies (that
        list's own AP depends on the order of tied predictions).
    """
    m = check_matches(matches)
    w = np.atleast_2d(np.asarray(weights, dtype=np.float64))
    if w.ndim != 2 or w.shape[1] != m["gt_counts"].shape[0]:
        raise ValueError(
            f"weighted_map: weights must be (S,) or (B, S) with S = {m['gt_counts'].shape[0]}, "
            f"got {np.shape(weights)}"
        )
    if not np.all(np.isfinite(w)) or np.any(w < 0):
        raise ValueError("weighted_map: weights must be finite and non-negative")
    order = np.argsort(-m["scores"], kind="stable")  # evaluate's ranking, ties by input order
    num_classes = m["gt_counts"].shape[1]
    num_gts = w @ m["gt_counts"].astype(np.float64)  # (B, C)
    ap = np.zeros_like(num_gts)
    for c in range(num_classes):
        ranked = order[m["labels"][order] == c]
        samples, tps = m["sample"][ranked], m["tp"][:, ranked]
        for b0 in range(0, w.shape[0], _CHUNK):
            wb, gb = w[b0 : b0 + _CHUNK], num_gts[b0 : b0 + _CHUNK, c]
            aps = [_weighted_ap(t, samples, wb, gb) for t in tps]
            ap[b0 : b0 + _CHUNK, c] = np.mean(aps, axis=0) if aps else 0.0
    has_gt = num_gts > 0
    count = has_gt.sum(axis=1)
    return np.where(count > 0, (ap * has_gt).sum(axis=1) / np.maximum(count, 1), 0.0)


def _scenes(records: Sequence[Mapping[str, Any]], what: str) -> np.ndarray:
    ref = records[0]["gt_counts"]
    for i, r in enumerate(records[1:], 1):
        if r["gt_counts"].shape != ref.shape or not np.array_equal(r["gt_counts"], ref):
            raise ValueError(
                f"{what}: record {i} was not scored on the same scenes as record 0 (GT counts differ); a "
                "paired bootstrap needs one scene set"
            )
    return ref


def paired_replicates(
    a: Sequence[Sequence[Mapping[str, Any]]],
    b: Sequence[Sequence[Mapping[str, Any]]],
    replicates: int = 1000,
    seed: int = 0,
    groups: Sequence[Any] | np.ndarray | None = None,
    memo: dict | None = None,
) -> np.ndarray:
    """Per pair, ``mean_conditions(mAP_a) - mean_conditions(mAP_b)`` in points on the scenes scored and on
    every replicate: one draw of the scenes per replicate, applied to every pair.

    Args: as :func:`paired_scene_bootstrap`.

    Returns:
        (P, 1 + B) float64: column 0 every weight 1 (the scenes scored), then the B replicates.

    Raises:
        ValueError: no pairs, unequal condition lists, records of different scenes.
    """
    if not a or len(a) != len(b):
        raise ValueError(
            f"paired_scene_bootstrap: need as many entries for a as for b (>= 1), got {len(a)}, {len(b)}"
        )
    pairs = []
    for i, (ra, rb) in enumerate(zip(a, b)):
        if not ra or len(ra) != len(rb):
            raise ValueError(f"paired_scene_bootstrap: pair {i} has {len(ra)} and {len(rb)} conditions")
        pairs.append(([check_matches(r, f"a[{i}]") for r in ra], [check_matches(r, f"b[{i}]") for r in rb]))
    counts = _scenes([r for pa, pb in pairs for r in (*pa, *pb)], "paired_scene_bootstrap")
    s = counts.shape[0]
    w = np.vstack([np.ones((1, s), dtype=np.int64), scene_weights(s, int(replicates), seed, groups)])
    memo = {} if memo is None else memo
    draws = (int(replicates), int(seed), None if groups is None else tuple(np.asarray(groups).tolist()))

    def mean_scores(checked: Sequence[Mapping[str, Any]], given: Sequence[Mapping[str, Any]]) -> np.ndarray:
        out = []
        for r, g in zip(checked, given):
            hit = memo.get((id(g), draws))
            if hit is None or hit[0] is not g:  # an id is reused once its object is gone: the object decides
                hit = memo[(id(g), draws)] = (g, weighted_map(r, w))
            out.append(hit[1])
        return np.mean(out, axis=0)

    return 100.0 * np.stack(
        [mean_scores(pa, ga) - mean_scores(pb, gb) for (pa, pb), ga, gb in zip(pairs, a, b)]
    )


def num_scenes(num_samples: int, groups: Sequence[Any] | np.ndarray | None) -> int:
    """How many scenes the bootstrap draws: ``num_samples``, or the distinct labels of ``groups``."""
    return int(num_samples if groups is None else np.unique(np.asarray(groups)).size)


def paired_scene_bootstrap(
    a: Sequence[Sequence[Mapping[str, Any]]],
    b: Sequence[Sequence[Mapping[str, Any]]],
    replicates: int = 1000,
    seed: int = 0,
    level: float = 0.95,
    groups: Sequence[Any] | np.ndarray | None = None,
    memo: dict | None = None,
) -> dict[str, Any]:
    """Scene bootstrap of ``mean_seeds(mean_conditions(mAP_a) - mean_conditions(mAP_b))``, in points.

    Args:
        a, b: one entry per paired seed, each a list of match records, one per condition. ``a[i]`` and
            ``b[i]`` list the same conditions in the same order, and every record was scored on the same
            scenes (same GT counts per sample and class).
        replicates: bootstrap draws.
        seed: seed of the draws.
        level: central coverage of the interval.
        groups: (S,) the scene of each sample, drawn together (:func:`scene_weights`); None: independent
            samples (SynthRoad: every sample is its own scene).
        memo: one dict for several calls: a record given again (the same object) is not rescored. It holds
            the records, and a key counts only for the same ``replicates``, ``seed`` and ``groups``.

    Returns:
        ``{diff, std, lo, hi, level, replicates, num_samples, num_scenes}``. ``diff`` is the statistic on the
        scenes scored (every weight 1). ``std`` is the replicates' standard deviation. ``lo`` and ``hi``
        bound the percentile interval. All are in mAP points.

    Raises:
        ValueError: no pairs, unequal condition lists, records of different scenes, bad ``level``.
    """
    if not 0.0 < level < 1.0:
        raise ValueError(f"paired_scene_bootstrap: level must be in (0, 1), got {level}")
    per_pair = paired_replicates(a, b, replicates, seed, groups, memo)
    stat = per_pair.mean(axis=0)
    reps = stat[1:]
    tail = 100 * (1 - level) / 2
    lo, hi = np.percentile(reps, [tail, 100 - tail])
    s = int(np.asarray(a[0][0]["gt_counts"]).shape[0])
    return {
        "diff": float(stat[0]),
        "std": float(np.std(reps, ddof=1)) if reps.size > 1 else 0.0,
        "lo": float(lo),
        "hi": float(hi),
        "level": float(level),
        "replicates": int(reps.size),
        "num_samples": s,
        "num_scenes": num_scenes(s, groups),
    }


# ------------------------------------------------------------------------------------------------ files


def write_match_file(
    path: str | Path,
    records: Mapping[str, Mapping[str, Any]],
    keys: Sequence[int],
    meta: Mapping[str, Any] | None = None,
    scenes: Sequence[Any] | None = None,
) -> Path:
    """Write match records to an ``.npz`` file, atomically.

    Args:
        path: the ``.npz`` file.
        records: condition name -> match record, every one on the same scenes.
        keys: (S,) the scenes' dataset indices, in the records' sample order.
        meta: JSON-able provenance (model, seed, data seed, split, checkpoint step).
        scenes: (S,) the scene of each sample (nuScenes / AV2 key frames share one), which the bootstrap
            draws as a unit; None: every sample is its own scene.

    Returns:
        The path written.
    """
    if not records:
        raise ValueError("write_match_file: no match records")
    arrays: dict[str, np.ndarray] = {
        "conditions": np.array(list(records), dtype=str),
        "keys": np.asarray(keys, dtype=np.int64),
        "meta": np.array(json.dumps(dict(meta or {}), sort_keys=True)),
    }
    arrays["scenes"] = np.array([str(x) for x in (arrays["keys"] if scenes is None else scenes)], dtype=str)
    if arrays["scenes"].shape != arrays["keys"].shape:
        raise ValueError(f"write_match_file: {len(arrays['scenes'])} scenes for {len(arrays['keys'])} keys")
    for i, (name, rec) in enumerate(records.items()):
        m = check_matches(rec, f"write_match_file: {name}")
        if m["gt_counts"].shape[0] != arrays["keys"].shape[0]:
            raise ValueError(
                f"write_match_file: {name} has {m['gt_counts'].shape[0]} scenes for "
                f"{arrays['keys'].shape[0]} keys"
            )
        arrays.update({f"c{i}_{k}": v for k, v in m.items()})
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return atomic_write_bytes(path, buf.getvalue())


def read_match_file(path: str | Path) -> dict[str, Any]:
    """Read :func:`write_match_file`'s file: ``{records: {condition: record}, keys (S,), scenes (S,), meta}``.

    Raises:
        ValueError: the file is missing, not a match file, or corrupt (the message names it).
    """
    if not Path(path).is_file():
        raise ValueError(f"{path}: no such match file")
    if not zipfile.is_zipfile(path):
        raise ValueError(f"{path}: not a readable match file (not an .npz archive)")
    try:
        with np.load(path, allow_pickle=False) as z:
            names = [str(c) for c in np.atleast_1d(z["conditions"])]
            keys, scenes = z["keys"].copy(), z["scenes"].astype(str)
            records = {}
            for i, name in enumerate(names):
                rec = check_matches({k: z[f"c{i}_{k}"] for k in MATCH_KEYS}, name)
                if rec["gt_counts"].shape[0] != keys.shape[0] or scenes.shape != keys.shape:
                    raise ValueError(f"{name}: {rec['gt_counts'].shape[0]} samples for {keys.shape[0]} keys")
                records[name] = rec
            return {"records": records, "keys": keys, "scenes": scenes, "meta": json.loads(str(z["meta"]))}
    except (
        KeyError,
        OSError,
        EOFError,
        ValueError,
        TypeError,
        NotImplementedError,
        zipfile.BadZipFile,
        zlib.error,
    ) as exc:
        raise ValueError(f"{path}: not a readable match file ({type(exc).__name__}: {exc})") from None


def match_file_name(model: str, seed: int | None = None) -> str:
    """``matches_<model>[-s<seed>].npz``: the file ``safemap-eval eval.save_matches=true`` writes."""
    return f"matches_{model.replace('/', '_')}" + (f"-s{seed}" if seed is not None else "") + ".npz"
