"""Per-scene results as small plain-text CSV files, from which every AP is recomputed exactly.

A folder holds one scene set (one split and data seed) and every run scored on it:

- ``gt.csv``: ``sample,key,scene,gt0,gt1,...``: per scored sample its dataset index, its scene (the unit a
  bootstrap draws) and its GT instances per class.
- ``runs.csv``: ``model,seed,reference,file,split,data_seed,step,conditions``: one line per run (a model's
  training draw), naming its predictions file and its conditions (``;``-separated, in order).
- ``<model>-s<seed>.csv.gz``: ``c,sample,label,score,tp``: the run's ranked predictions, gzip-compressed
  without a time stamp (the same records give the same bytes; a plain ``.csv`` reads too); ``c`` is the
  condition's place in the run's ``conditions`` (from 0). The rows of a condition and class are in
  ``evaluate``'s ranking order (descending score, ties by input order). ``tp`` holds one ``0``/``1`` per
  Chamfer threshold.

Two steps keep the files small, and both leave every AP unchanged, under any scene weights:

- **Scores rounded** to :data:`SCORE_DIGITS` decimals. The rows are written in rank order and the reader's
  sort is stable, so rounding (which is monotone) cannot reorder them.
- **Tails dropped**: a prediction ranked after the last true positive of its condition and class, at every
  threshold, is dropped. AP needs the false positives ranked before each true positive only
  (:func:`~safemap_geo.eval.bootstrap.weighted_map`), and weights never change the ranking.

The records read back are :mod:`~safemap_geo.eval.bootstrap` match records (``sample``, ``labels``,
``scores``, ``tp``, ``gt_counts``).
"""

from __future__ import annotations

import csv
import gzip
import io
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from safemap_geo.eval.bootstrap import check_matches
from safemap_geo.utils.io import atomic_write_bytes, atomic_write_text

__all__ = [
    "GT_FILE",
    "RUNS_FILE",
    "RUN_FIELDS",
    "SCORE_DIGITS",
    "predictions_file_name",
    "read_predictions_csv",
    "read_scene_folder",
    "records_to_csv",
    "write_scene_folder",
]

GT_FILE = "gt.csv"
RUNS_FILE = "runs.csv"
RUN_FIELDS = ("model", "seed", "reference", "file", "split", "data_seed", "step", "conditions")
SCORE_DIGITS = 3
HEADER = ["c", "sample", "label", "score", "tp"]


def predictions_file_name(model: str, seed: int | None) -> str:
    """``<model>-s<seed>.csv.gz`` (``/`` in the model name -> ``_``; no ``-s`` part without a seed)."""
    return model.replace("/", "_") + ("" if seed is None else f"-s{int(seed)}") + ".csv.gz"


def _predictions_text(path: Path) -> str:
    """The text of a predictions file, gzip-compressed (``.gz``) or plain."""
    data = path.read_bytes()
    if path.suffix == ".gz":
        try:
            data = gzip.decompress(data)
        except (OSError, EOFError) as exc:
            raise ValueError(f"{path}: not a readable gzip file ({exc})") from None
    return data.decode("utf-8")


def _ranked_kept(m: Mapping[str, np.ndarray]) -> np.ndarray:
    """(K,) indices of the predictions kept, grouped by class, each class in rank order up to its last TP."""
    order = np.argsort(-m["scores"], kind="stable")
    keep = []
    for c in range(m["gt_counts"].shape[1]):
        ranked = order[m["labels"][order] == c]
        hits = np.flatnonzero(m["tp"][:, ranked].any(axis=0))
        keep.append(ranked[: hits[-1] + 1] if hits.size else ranked[:0])
    return np.concatenate(keep) if keep else np.zeros(0, dtype=np.int64)


def records_to_csv(records: Mapping[str, Mapping[str, Any]]) -> str:
    """The ``c,sample,label,score,tp`` text of one run's match records (condition -> record; ``c`` counts
    the conditions in the order given).

    Raises:
        ValueError: no records, a record that is not a match record.
    """
    if not records:
        raise ValueError("records_to_csv: no match records")
    buf = io.StringIO()
    out = csv.writer(buf, lineterminator="\n")
    out.writerow(HEADER)
    for c, (name, rec) in enumerate(records.items()):
        m = check_matches(rec, name)
        for i in _ranked_kept(m):
            bits = "".join("1" if b else "0" for b in m["tp"][:, i])
            score = f"{float(m['scores'][i]):.{SCORE_DIGITS}f}"
            out.writerow([c, int(m["sample"][i]), int(m["labels"][i]), score, bits])
    return buf.getvalue()


def read_predictions_csv(
    text: str, gt_counts: np.ndarray, conditions: Sequence[str], what: str = "predictions"
) -> dict[str, dict]:
    """Condition -> match record of :func:`records_to_csv`'s text, on the scene set of ``gt_counts`` (S, C),
    for each of ``conditions`` in order (a condition without a line kept no prediction: an empty record).

    Raises:
        ValueError: a wrong header, a malformed line, ``tp`` of unequal lengths (the message names ``what``
            and the line).
    """
    lines = csv.reader(io.StringIO(text))
    if next(lines, None) != HEADER:
        raise ValueError(f"{what}: not a predictions file (header {','.join(HEADER)})")
    cols: dict[int, list[list[Any]]] = {}
    for n, line in enumerate(lines, start=2):
        try:
            c, sample, label, score, bits = line
            entry = [int(sample), int(label), float(score), [b == "1" for b in bits]]
            if not bits or set(bits) - {"0", "1"} or not 0 <= int(c) < len(conditions):
                raise ValueError(f"condition {c}, tp {bits!r}")
        except ValueError as exc:
            raise ValueError(f"{what}, line {n}: malformed ({exc})") from None
        cols.setdefault(int(c), []).append(entry)
    out = {}
    for c, name in enumerate(conditions):
        entries = cols.get(c, [])
        if len({len(e[3]) for e in entries}) > 1:
            raise ValueError(f"{what}: condition {name!r} has tp of unequal lengths")
        rec = {
            "sample": np.array([e[0] for e in entries], dtype=np.int64),
            "labels": np.array([e[1] for e in entries], dtype=np.int64),
            "scores": np.array([e[2] for e in entries], dtype=np.float64),
            "tp": np.array([e[3] for e in entries], dtype=bool).reshape(len(entries), -1 if entries else 0).T,
            "gt_counts": gt_counts,
        }
        out[name] = check_matches(rec, f"{what}: {name}")
    return out


def _gt_text(keys: Sequence[int], scenes: Sequence[Any], gt_counts: np.ndarray) -> str:
    buf = io.StringIO()
    out = csv.writer(buf, lineterminator="\n")
    out.writerow(["sample", "key", "scene", *(f"gt{c}" for c in range(gt_counts.shape[1]))])
    for i, (k, s) in enumerate(zip(keys, scenes)):
        out.writerow([i, int(k), str(s), *(int(x) for x in gt_counts[i])])
    return buf.getvalue()


def write_scene_folder(
    folder: str | Path, runs: Sequence[Mapping[str, Any]], keep_others: bool = False
) -> list[Path]:
    """Write ``gt.csv``, ``runs.csv`` and one predictions file per run into ``folder``, atomically each.

    Args:
        runs: per run ``{meta, records, keys, scenes}`` (:func:`~safemap_geo.eval.bootstrap.read_match_file`'s
            dict): ``meta`` holds ``model`` and, where known, ``seed``, ``reference``, ``split``,
            ``data_seed`` and ``step``.
        keep_others: keep listing the folder's runs that this call does not rewrite (their files stay as
            they are), so that adding some models to a folder keeps the others; the folder's ``gt.csv``
            must then hold the same scenes.

    Returns:
        The paths written.

    Raises:
        ValueError: no runs, runs of other scenes (keys, scenes or GT differ), two runs of one model and
            seed, records of one run with different GT.
    """
    if not runs:
        raise ValueError("write_scene_folder: no runs")
    first = runs[0]
    gt = next(iter(first["records"].values()))["gt_counts"]
    table, written = [], []
    for run in runs:
        name = predictions_file_name(run["meta"]["model"], run["meta"].get("seed"))
        same = np.array_equal(run["keys"], first["keys"]) and list(run["scenes"]) == list(first["scenes"])
        if not same or any(not np.array_equal(r["gt_counts"], gt) for r in run["records"].values()):
            raise ValueError(f"write_scene_folder: {name} was scored on other scenes than the first run")
        if any(t["file"] == name for t in table):
            raise ValueError(f"write_scene_folder: two runs write {name} (one model and seed)")
        if any(";" in c for c in run["records"]):
            raise ValueError(f"write_scene_folder: a condition name of {name} holds ';'")
        meta = {k: run["meta"].get(k) for k in RUN_FIELDS}
        table.append({**meta, "file": name, "conditions": ";".join(run["records"])})
    gt_text = _gt_text(first["keys"], first["scenes"], gt)
    kept = _kept_rows(Path(folder), gt_text, {t["file"] for t in table}) if keep_others else []
    for run, t in zip(runs, table):
        text = records_to_csv(run["records"]).encode("utf-8")
        written.append(atomic_write_bytes(Path(folder) / t["file"], gzip.compress(text, mtime=0)))
    written.append(atomic_write_text(Path(folder) / GT_FILE, gt_text))
    buf = io.StringIO()
    out = csv.DictWriter(buf, RUN_FIELDS, lineterminator="\n")
    out.writeheader()
    out.writerows(kept)
    out.writerows({k: "" if v is None else v for k, v in t.items()} for t in table)
    written.append(atomic_write_text(Path(folder) / RUNS_FILE, buf.getvalue()))
    return written


def _kept_rows(root: Path, gt_text: str, rewritten: set[str]) -> list[dict[str, str]]:
    """The rows of ``root``'s ``runs.csv`` whose files are not in ``rewritten`` (none without a folder)."""
    if not (root / RUNS_FILE).is_file():
        return []
    if not (root / GT_FILE).is_file() or (root / GT_FILE).read_text(encoding="utf-8") != gt_text:
        raise ValueError(f"write_scene_folder: {root} holds runs of other scenes; write to another folder")
    return [r for r in _runs_table(root) if r.get("file") not in rewritten]


def _runs_table(root: Path) -> list[dict[str, str]]:
    """The rows of ``root``'s ``runs.csv``, as read."""
    with open(root / RUNS_FILE, encoding="utf-8", newline="") as fh:
        return list(csv.DictReader(fh))


def _int_or_none(value: str) -> int | None:
    return int(value) if value not in ("", None) else None


def read_scene_folder(folder: str | Path) -> dict[str, Any]:
    """Read :func:`write_scene_folder`'s folder: ``{runs: [{meta, records}], keys (S,), scenes (S,),
    gt_counts (S, C)}``; ``meta`` has :data:`RUN_FIELDS` (``seed``, ``data_seed``, ``step`` as ints or None;
    ``reference`` a string or None).

    Raises:
        ValueError: the folder lacks a file, or a file is malformed (the message names it).
    """
    root = Path(folder)
    for name in (GT_FILE, RUNS_FILE):
        if not (root / name).is_file():
            raise ValueError(f"{root}: no {name} (not a per-scene results folder)")
    with open(root / GT_FILE, encoding="utf-8", newline="") as fh:
        gt_rows = list(csv.DictReader(fh))
    try:
        keys = np.array([int(r["key"]) for r in gt_rows], dtype=np.int64)
        scenes = np.array([r["scene"] for r in gt_rows], dtype=str)
        classes = sorted((k for k in gt_rows[0] if k.startswith("gt")), key=lambda k: int(k[2:]))
        gt_counts = np.array([[int(r[c]) for c in classes] for r in gt_rows], dtype=np.int64)
    except (KeyError, ValueError, IndexError, TypeError) as exc:
        raise ValueError(f"{root / GT_FILE}: malformed ({type(exc).__name__}: {exc})") from None
    runs = []
    for t in _runs_table(root):
        path = root / str(t.get("file"))
        if not path.is_file():
            raise ValueError(f"{root / RUNS_FILE}: names {path.name}, which is not in the folder")
        meta = {k: t.get(k) or None for k in RUN_FIELDS if k != "conditions"}
        meta.update({k: _int_or_none(t.get(k, "")) for k in ("seed", "data_seed", "step")})
        names = [c for c in (t.get("conditions") or "").split(";") if c]
        records = read_predictions_csv(_predictions_text(path), gt_counts, names, str(path))
        runs.append({"meta": meta, "records": records})
    return {"runs": runs, "keys": keys, "scenes": scenes, "gt_counts": gt_counts}
