"""Validation and JSON I/O of vectorized map samples (predictions and ground truth).

In memory, a data set is a sequence of per-sample dicts:

- prediction sample: ``pts`` -- a sequence of K polylines, each array-like of shape (P_k, 2) in metres in the
  ego frame (or one (K, P, 2) array), ``labels`` (K,) int class indices, ``scores`` (K,) float confidences;
- ground-truth sample: ``pts`` and ``labels`` as above.

Extra keys (e.g. ``token``) are allowed and ignored, except ``token``, which error messages quote.
Validation packs a data set into an :class:`InstanceSet`: every polyline of every sample, flattened in sample
order and, within a sample, in input order. Errors are ``ValueError`` naming the sample (and instance).
Files: :mod:`safemap_geo.eval.vector_files`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from safemap_geo.utils.conventions import CLASSES

__all__ = [
    "DEFAULT_CLASS_NAMES",
    "FORMAT",
    "InstanceSet",
    "jsonable",
    "pack_samples",
    "to_numpy",
]

DEFAULT_CLASS_NAMES = CLASSES
FORMAT = "safemap-vectors/1"


@dataclass(frozen=True)
class InstanceSet:
    """Polylines of a whole data set, flattened over samples (sample-major, input order within a sample).

    Attributes:
        vertices: (V, 2) float64, the vertices of all polylines, concatenated.
        counts: (N,) int64, number of vertices of each polyline (``counts.sum() == V``).
        sample: (N,) int64, index of the sample each polyline belongs to (non-decreasing).
        labels: (N,) int64 class index in ``[0, num_classes)``.
        scores: (N,) float64 confidences, or ``None`` for ground truth.
        num_samples: number of samples (including samples with no polyline).
    """

    vertices: np.ndarray
    counts: np.ndarray
    sample: np.ndarray
    labels: np.ndarray
    scores: np.ndarray | None
    num_samples: int

    def __len__(self) -> int:
        return int(self.counts.shape[0])


def _where(kind: str, index: int, sample: Any) -> str:
    token = sample.get("token") if isinstance(sample, Mapping) else None
    return f"{kind}[{index}]" + (f" (token {token!r})" if token is not None else "")


def _as_polylines(pts: Any, where: str) -> list[np.ndarray]:
    """``pts`` of one sample -> list of (P_k, 2) float64 arrays (shape-checked, not yet finite-checked)."""
    if hasattr(pts, "__array__"):
        arr = np.asarray(to_numpy(pts))
        if arr.ndim == 1 and arr.size == 0:
            return []
        if arr.ndim != 3 or arr.shape[-1] != 2:
            raise ValueError(f"{where}: 'pts' has shape {arr.shape}, expected (K, P, 2) or a list of (P, 2)")
        return list(np.asarray(arr, dtype=np.float64))
    if isinstance(pts, str | bytes) or not isinstance(pts, Sequence):
        raise ValueError(f"{where}: 'pts' must be a sequence of (P, 2) polylines, got {type(pts).__name__}")
    if len(pts) == 0:
        return []
    try:  # fast path: every polyline has the same number of points
        arr = np.asarray(pts, dtype=np.float64)
    except (ValueError, TypeError):
        arr = None
    if arr is not None and arr.ndim == 3 and arr.shape[-1] == 2:
        return list(arr)
    return [_as_polyline(p, f"{where}: instance {k}") for k, p in enumerate(pts)]


def _as_polyline(p: Any, where: str) -> np.ndarray:
    try:
        arr = np.asarray(to_numpy(p), dtype=np.float64)
    except (ValueError, TypeError) as exc:
        raise ValueError(
            f"{where}: points are not a numeric (P, 2) array (ragged or non-numeric): {exc}"
        ) from None
    if arr.size == 0:
        return arr.reshape(0, 2)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{where}: points have shape {arr.shape}, expected (P, 2)")
    return arr


def to_numpy(x: Any) -> Any:
    """Tensors (torch, jax, ...) -> numpy without importing their libraries; anything else unchanged."""
    for attr in ("detach", "cpu"):
        if hasattr(x, attr) and callable(getattr(x, attr)) and not isinstance(x, np.ndarray):
            x = getattr(x, attr)()
    return np.asarray(x) if hasattr(x, "__array__") else x


def _as_vector(values: Any, name: str, k: int, where: str, integer: bool) -> np.ndarray:
    try:
        arr = np.asarray(to_numpy(values))
    except (ValueError, TypeError) as exc:
        raise ValueError(f"{where}: '{name}' is not a numeric vector: {exc}") from None
    if arr.ndim == 0 or (arr.ndim != 1 and arr.size):
        raise ValueError(f"{where}: '{name}' must be a 1-D sequence, got shape {arr.shape}")
    arr = arr.reshape(-1)
    if arr.shape[0] != k:
        raise ValueError(f"{where}: '{name}' has {arr.shape[0]} entries but 'pts' has {k} polylines")
    if arr.size and not (np.issubdtype(arr.dtype, np.number) or arr.dtype == bool):
        raise ValueError(f"{where}: '{name}' must be numeric, got dtype {arr.dtype}")
    arr = arr.astype(np.float64)
    if not np.isfinite(arr).all():
        bad = int(np.flatnonzero(~np.isfinite(arr))[0])
        raise ValueError(f"{where}: '{name}'[{bad}] is not finite ({arr[bad]})")
    if integer:
        if not np.array_equal(arr, np.round(arr)):
            bad = int(np.flatnonzero(arr != np.round(arr))[0])
            raise ValueError(f"{where}: '{name}'[{bad}] = {arr[bad]} is not an integer class index")
        return arr.astype(np.int64)
    return arr


def _check_sample(sample: Any, required: tuple[str, ...], where: str) -> None:
    if not isinstance(sample, Mapping):
        raise ValueError(f"{where}: expected a dict with keys {list(required)}, got {type(sample).__name__}")
    missing = [key for key in required if key not in sample]
    if missing:
        raise ValueError(f"{where}: missing key(s) {missing} (has {sorted(map(str, sample))})")


def _sample_labels(values: Any, k: int, num_classes: int, where: str) -> np.ndarray:
    """(K,) int64 class indices of one sample's K polylines, each in ``[0, num_classes)``."""
    lab = _as_vector(values, "labels", k, where, integer=True)
    if k and (lab.min() < 0 or lab.max() >= num_classes):
        bad = int(np.flatnonzero((lab < 0) | (lab >= num_classes))[0])
        raise ValueError(
            f"{where}: unknown label {lab[bad]} at instance {bad} (expected 0..{num_classes - 1})"
        )
    return lab


def _kept(lines: list[np.ndarray], is_pred: bool, where: str) -> np.ndarray:
    """(K,) bool, the polylines of one sample that are packed: a prediction with fewer than 2 points is
    dropped (as MapTR does); every ground-truth polyline must have at least 2."""
    num_pts = np.array([len(p) for p in lines], dtype=np.int64)
    if is_pred:
        return num_pts >= 2
    if lines and num_pts.min() < 2:
        bad = int(np.flatnonzero(num_pts < 2)[0])
        raise ValueError(f"{where}: instance {bad} has {num_pts[bad]} point(s); a polyline needs >= 2")
    return np.ones(len(lines), dtype=bool)


def _pack_sample(
    sample: Any, index: int, kind: str, num_classes: int
) -> tuple[list[np.ndarray], np.ndarray, np.ndarray, np.ndarray | None]:
    """Sample ``index`` of a data set, validated: its M kept polylines (each (P_k, 2) float64, not yet
    finite-checked), their (M,) instance indices in the sample, (M,) labels and (predictions) (M,) scores."""
    is_pred = kind == "predictions"
    where = _where(kind, index, sample)
    _check_sample(sample, ("pts", "labels", "scores") if is_pred else ("pts", "labels"), where)
    lines = _as_polylines(sample["pts"], where)
    k = len(lines)
    lab = _sample_labels(sample["labels"], k, num_classes, where)
    sc = _as_vector(sample["scores"], "scores", k, where, integer=False) if is_pred else None
    keep = _kept(lines, is_pred, where)
    kept = [p for p, keep_p in zip(lines, keep) if keep_p]
    return kept, np.flatnonzero(keep), lab[keep], None if sc is None else sc[keep]


def _check_finite_vertices(
    vertices: np.ndarray,
    counts: np.ndarray,
    sample_ids: list[np.ndarray],
    instance_ids: list[np.ndarray],
    kind: str,
    samples: Sequence[Mapping[str, Any]],
) -> None:
    """Refuse a non-finite vertex of the packed (V, 2) ``vertices``, naming its sample and instance."""
    if not np.isfinite(vertices).all():
        v = int(np.flatnonzero(~np.isfinite(vertices).all(axis=1))[0])
        line = int(np.searchsorted(np.cumsum(counts), v, side="right"))
        s, k = int(np.concatenate(sample_ids)[line]), int(np.concatenate(instance_ids)[line])
        raise ValueError(
            f"{_where(kind, s, samples[s])}: instance {k} has a non-finite point {vertices[v].tolist()}"
        )


def pack_samples(
    samples: Sequence[Mapping[str, Any]],
    num_classes: int,
    kind: str = "predictions",
) -> InstanceSet:
    """Validate a data set and flatten it into an :class:`InstanceSet`.

    Args:
        samples: per-sample dicts (see the module docstring).
        num_classes: labels must lie in ``[0, num_classes)``.
        kind: ``"predictions"`` (needs ``scores``; polylines with fewer than 2 points are dropped, as MapTR
            does) or ``"ground_truth"`` (no scores; every polyline needs at least 2 points).

    Returns:
        The flattened :class:`InstanceSet`.

    Raises:
        ValueError: naming the sample (and instance) for missing keys, ragged or non-(P, 2) points, NaN/inf,
            unknown labels, length mismatches, or a ground-truth polyline with fewer than 2 points.
    """
    if kind not in ("predictions", "ground_truth"):
        raise ValueError(f"kind must be 'predictions' or 'ground_truth', got {kind!r}")
    is_pred = kind == "predictions"
    if isinstance(samples, Mapping) or isinstance(samples, str | bytes) or not isinstance(samples, Sequence):
        raise ValueError(f"{kind}: expected a sequence of per-sample dicts, got {type(samples).__name__}")
    polylines: list[np.ndarray] = []
    sample_ids: list[np.ndarray] = []
    instance_ids: list[np.ndarray] = []
    labels: list[np.ndarray] = []
    scores: list[np.ndarray] = []
    for i, sample in enumerate(samples):
        lines, instances, lab, sc = _pack_sample(sample, i, kind, num_classes)
        polylines.extend(lines)
        instance_ids.append(instances)
        sample_ids.append(np.full(len(instances), i, dtype=np.int64))
        labels.append(lab)
        if sc is not None:
            scores.append(sc)
    counts = np.array([len(p) for p in polylines], dtype=np.int64)
    vertices = np.concatenate(polylines) if polylines else np.zeros((0, 2))
    _check_finite_vertices(vertices, counts, sample_ids, instance_ids, kind, samples)
    cat = lambda xs, dt: np.concatenate(xs).astype(dt) if xs else np.zeros(0, dt)  # noqa: E731
    return InstanceSet(
        vertices=vertices,
        counts=counts,
        sample=cat(sample_ids, np.int64),
        labels=cat(labels, np.int64),
        scores=cat(scores, np.float64) if is_pred else None,
        num_samples=len(samples),
    )


# ----------------------------------------------------------------------------------------------- JSON files


def jsonable(x: Any) -> Any:
    """Strict-JSON-safe copy: mappings (keys as str), sequences, arrays and tensors (as lists), numpy scalars,
    paths (as str); non-finite floats -> None."""
    if isinstance(x, Mapping):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [jsonable(v) for v in x]
    if hasattr(x, "__array__") and not isinstance(x, np.ndarray):
        x = to_numpy(x)
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, Path):
        return str(x)
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x
