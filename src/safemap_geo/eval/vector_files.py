"""JSON files of vectorized map samples: reading (three layouts), writing, and aligning two files by token.

On disk (the schema, see ``docs/eval.md``)::

    {"format": "safemap-vectors/1",                       # optional
     "class_names": ["divider", "ped_crossing", "boundary"],  # optional
     "samples": [{"token": "...", "pts": [[[x, y], ...], ...], "labels": [0, ...], "scores": [0.9, ...]}]}

A bare list of samples and MapTR's submission layout (``{"results": {token: {"vectors": [{"pts", "type" |
"cls_name", "confidence_level"}]}}}``) are read too. Labels in a file may be class names.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from safemap_geo.eval.io import DEFAULT_CLASS_NAMES, FORMAT, jsonable

__all__ = ["align_samples", "load_samples", "samples_to_json"]


def _labels_from_json(labels: Any, class_names: Sequence[str], where: str) -> list[int]:
    if not isinstance(labels, list):
        raise ValueError(f"{where}: 'labels' must be a list, got {type(labels).__name__}")
    out = []
    for k, lab in enumerate(labels):
        if isinstance(lab, str):
            if lab not in class_names:
                raise ValueError(
                    f"{where}: unknown label {lab!r} at instance {k} (classes {list(class_names)})"
                )
            out.append(list(class_names).index(lab))
        elif isinstance(lab, bool) or not isinstance(lab, int | float):
            raise ValueError(f"{where}: label {lab!r} at instance {k} is neither a class index nor a name")
        else:
            out.append(lab)
    return out


def _from_maptr_results(results: Mapping[str, Any], class_names: Sequence[str]) -> list[dict[str, Any]]:
    samples = []
    for token, entry in results.items():
        vectors = entry.get("vectors", []) if isinstance(entry, Mapping) else entry
        where = f"results[{token!r}]"
        if not isinstance(vectors, list):
            raise ValueError(f"{where}: 'vectors' must be a list")
        pts, labels, scores = [], [], []
        for k, vec in enumerate(vectors):
            if not isinstance(vec, Mapping) or "pts" not in vec:
                raise ValueError(f"{where}: vector {k} needs a 'pts' key")
            pts.append(vec["pts"])
            labels.append(vec["type"] if "type" in vec else vec.get("cls_name", vec.get("label")))
            scores.append(vec.get("confidence_level", vec.get("score", 1.0)))
        samples.append({"token": token, "pts": pts, "labels": labels, "scores": scores})
    return samples


def load_samples(
    path: str | Path, class_names: Sequence[str] | None = None
) -> tuple[list[dict[str, Any]], tuple[str, ...]]:
    """Read a vectors JSON file (predictions or ground truth).

    Args:
        path: the file.
        class_names: class names to map string labels; default the file's ``class_names`` or
            :data:`DEFAULT_CLASS_NAMES`.

    Returns:
        ``(samples, class_names)``: per-sample dicts with ``pts`` (list of lists), ``labels`` (int list) and,
        when present, ``scores`` and ``token``; and the class names in use. Not yet validated numerically:
        pass the samples to :func:`pack_samples` (``evaluate`` does).

    Raises:
        ValueError: the file is not JSON or not one of the accepted layouts, or a label name is unknown.
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON ({exc})") from None
    file_classes = data.get("class_names") if isinstance(data, Mapping) else None
    names = tuple(class_names or file_classes or DEFAULT_CLASS_NAMES)
    if isinstance(data, list):
        samples = data
    elif isinstance(data, Mapping) and isinstance(data.get("samples"), list):
        samples = data["samples"]
    elif isinstance(data, Mapping) and isinstance(data.get("results"), Mapping):
        samples = _from_maptr_results(data["results"], names)
    else:
        raise ValueError(
            f"{path}: expected a list of samples, {{'samples': [...]}} or MapTR's {{'results': {{token: "
            "...}}"
        )
    out = []
    for i, sample in enumerate(samples):
        where = f"{path.name}: sample[{i}]" + (
            f" (token {sample.get('token')!r})" if isinstance(sample, Mapping) and "token" in sample else ""
        )
        if not isinstance(sample, Mapping):
            raise ValueError(f"{where}: expected an object, got {type(sample).__name__}")
        sample = dict(sample)
        if "labels" in sample:
            sample["labels"] = _labels_from_json(sample["labels"], names, where)
        out.append(sample)
    return out, names


def align_samples(
    predictions: Sequence[Mapping[str, Any]], ground_truth: Sequence[Mapping[str, Any]]
) -> list[Mapping[str, Any]]:
    """Order ``predictions`` like ``ground_truth``: by ``token`` when every sample of both has one, else by
    position.

    Returns:
        The predictions, one per ground-truth sample, in ground-truth order. A ground-truth token with no
        prediction gets an empty prediction sample (all its GT then count as misses).

    Raises:
        ValueError: positional alignment with different lengths, duplicate tokens, or prediction tokens that
            are not in the ground truth.
    """
    have_tokens = all(isinstance(s, Mapping) and "token" in s for s in (*predictions, *ground_truth))
    if not have_tokens or not ground_truth:
        if len(predictions) != len(ground_truth):
            raise ValueError(
                f"{len(predictions)} prediction samples but {len(ground_truth)} ground-truth samples "
                "(give every sample a 'token' to align them by token)"
            )
        return list(predictions)
    by_token: dict[Any, Mapping[str, Any]] = {}
    for i, s in enumerate(predictions):
        if s["token"] in by_token:
            raise ValueError(f"predictions[{i}]: duplicate token {s['token']!r}")
        by_token[s["token"]] = s
    gt_tokens = [s["token"] for s in ground_truth]
    if len(set(gt_tokens)) != len(gt_tokens):
        dup = next(t for t in gt_tokens if gt_tokens.count(t) > 1)
        raise ValueError(f"ground_truth: duplicate token {dup!r}")
    unknown = set(by_token) - set(gt_tokens)
    if unknown:
        raise ValueError(f"prediction token(s) not in the ground truth: {sorted(map(str, unknown))[:5]}")
    empty = {"pts": [], "labels": [], "scores": []}
    return [by_token.get(t, {"token": t, **empty}) for t in gt_tokens]


def samples_to_json(
    samples: Sequence[Mapping[str, Any]], class_names: Sequence[str] = DEFAULT_CLASS_NAMES
) -> dict[str, Any]:
    """Per-sample dicts (numpy arrays allowed) -> the JSON document of the schema (``json.dump`` it)."""
    return {"format": FORMAT, "class_names": list(class_names), "samples": jsonable(list(samples))}
