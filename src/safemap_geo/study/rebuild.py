"""Tables rebuilt from committed per-scene results (:mod:`~safemap_geo.eval.scene_csv` folders).

A markdown file marks each rebuilt table with a pair of comments; what lies between them is replaced::

    <!-- rebuilt: comparisons data=scenes/decisive study=decisive -->
    ...
    <!-- /rebuilt -->

``data`` is the per-scene folder, relative to the markdown file. The kinds:

- ``comparisons``: the ``compare:`` list of ``conf/study/<study>.yaml`` (or ``pairs=a/b,c/d`` for a subset:
  every entry the study lists for those pairs, with their conditions and labels),
  each paired by draw and with its joint interval over seeds and scenes
  (:func:`~safemap_geo.eval.joint_bootstrap.joint_scene_bootstrap`, ``replicates=``, default 1000);
- ``arms``: per model (every model of the folder, or the ``models=a,b`` subset in that order), the mean mAP
  (%) over its draws of each condition kind (``kinds=full,missing``).

Either kind takes ``seeds=0,1`` to read those training seeds only, so a report of some seeds keeps its
tables when the folder gains the later ones.

Every number is recomputed from the per-scene files: the per-condition mAP with every scene weight 1, the
rest from those.
"""

from __future__ import annotations

import re
import shlex
import statistics
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

__all__ = ["BLOCK", "export_study", "rebuild_file", "rebuild_text", "render", "scene_rows"]

BLOCK = re.compile(r"(<!-- rebuilt: (?P<spec>[^>]*?) -->\n)(?P<body>.*?)(<!-- /rebuilt -->)", re.S)
DEFAULT_REPLICATES = 1000


def scene_rows(data: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Report rows ``{model, condition, mAP, seed, reference, split, data_seed}`` of a
    :func:`~safemap_geo.eval.scene_csv.read_scene_folder` dict: each record's mAP with every weight 1."""
    import numpy as np

    from safemap_geo.eval.bootstrap import weighted_map

    ones = np.ones(len(data["keys"]))
    rows = []
    for run in data["runs"]:
        meta = run["meta"]
        for name, rec in run["records"].items():
            rows.append(
                {
                    "model": meta["model"],
                    "condition": name,
                    "mAP": float(weighted_map(rec, ones)[0]),
                    **{k: meta.get(k) for k in ("seed", "reference", "split", "data_seed")},
                }
            )
    return rows


def _comparisons(data: Mapping[str, Any], spec: Mapping[str, str]) -> str:
    from safemap_geo.eval.joint_bootstrap import joint_scene_bootstrap
    from safemap_geo.eval.paired import comparisons_to_markdown, draw_key, paired_difference
    from safemap_geo.study.plan import load_study

    rows = scene_rows(data)
    if "pairs" in spec:
        wanted = [p.split("/") for p in spec["pairs"].split(",")]
        entries = [{"a": a, "b": b} for a, b in wanted]
    else:
        entries = list(load_study(spec.get("study", "decisive")).get("compare") or [])
    if "pairs" in spec and "study" in spec:  # the subset keeps every entry the study lists for a pair
        listed: dict[tuple[str, str], list[dict]] = {}
        for c in load_study(spec["study"]).get("compare") or []:
            listed.setdefault((c["a"], c["b"]), []).append(c)
        entries = [c for e in entries for c in listed.get((e["a"], e["b"]), [e])]
    models = {r["model"] for r in rows}
    runs = {(run["meta"]["model"], draw_key(run["meta"])): run["records"] for run in data["runs"]}
    lines = []
    for c in entries:
        if not {c["a"], c["b"]} <= models:
            continue
        line = paired_difference(rows, c["a"], c["b"], c.get("conditions", "missing"), c.get("target"))
        line["label"] = c.get("label")
        names = _names(rows, c["a"], line["conditions"])
        a = [[runs[(c["a"], d)][n] for n in names] for d in line["draws"]]
        b = [[runs[(c["b"], d)][n] for n in names] for d in line["draws"]]
        reps = int(spec.get("replicates", DEFAULT_REPLICATES))
        line["scene"] = joint_scene_bootstrap(a, b, reps, groups=data["scenes"]) if a else None
        lines.append(line)
    if not lines:
        raise ValueError("rebuilt comparisons: no comparison has both arms in the per-scene folder")
    return comparisons_to_markdown(lines)


def _names(rows: Sequence[Mapping[str, Any]], model: str, want: str | Sequence[str]) -> list[str]:
    """The conditions of a comparison: ``model``'s conditions of kind ``want``, or the list given."""
    from safemap_geo.eval.conditions import parse_condition

    if isinstance(want, str):
        mine = {r["condition"] for r in rows if r["model"] == model}
        return sorted(n for n in mine if parse_condition(n).kind == want)
    return list(want)


def _arms(data: Mapping[str, Any], spec: Mapping[str, str]) -> str:
    from safemap_geo.eval.paired import draw_means
    from safemap_geo.eval.tables import md_table

    rows = scene_rows(data)
    kinds = spec.get("kinds", "full,missing").split(",")
    present = list(dict.fromkeys(r["model"] for r in rows))
    models = spec["models"].split(",") if "models" in spec else present
    missing = [m for m in models if m not in present]
    if missing:
        raise ValueError(f"rebuilt arms: models not in the per-scene folder: {missing}")
    body = []
    for model in models:
        line, draws = [model], 0
        for kind in kinds:
            names = _names(rows, model, kind)
            means = draw_means(rows, model, names) if names else {}
            draws = max(draws, len(means))
            line.append(f"{100 * statistics.fmean(means.values()):.2f}" if means else "-")
        body.append([*line, str(draws)])
    return md_table(["model", *kinds, "draws"], body) + "\n"


KINDS = {"comparisons": _comparisons, "arms": _arms}


def render(kind: str, spec: Mapping[str, str], base: Path) -> str:
    """The markdown of one rebuilt table of ``kind`` with ``spec`` (its ``key=value`` words; ``data``
    relative to ``base``)."""
    from safemap_geo.eval.scene_csv import read_scene_folder

    if kind not in KINDS:
        raise ValueError(f"rebuilt table: unknown kind {kind!r}; known: {sorted(KINDS)}")
    if "data" not in spec:
        raise ValueError(f"rebuilt table {kind}: needs data=<per-scene folder>")
    data = read_scene_folder(base / spec["data"])
    if "seeds" in spec:
        try:
            seeds = {int(x) for x in spec["seeds"].split(",")}
        except ValueError:
            raise ValueError(f"rebuilt table {kind}: seeds= takes integers, got {spec['seeds']!r}") from None
        runs = [r for r in data["runs"] if r["meta"].get("seed") in seeds]
        if not runs:
            raise ValueError(f"rebuilt table {kind}: no run of seeds {sorted(seeds)} in {spec['data']}")
        data = {**data, "runs": runs}
    return KINDS[kind](data, spec)


def _parse(words: str, where: str) -> tuple[str, dict[str, str]]:
    parts = shlex.split(words)
    bad = [p for p in parts[1:] if "=" not in p]
    if not parts or bad:
        raise ValueError(f"{where}: a rebuilt table needs '<kind> key=value ...', got {words!r}")
    return parts[0], dict(p.split("=", 1) for p in parts[1:])


def rebuild_text(text: str, base: Path, where: str = "markdown") -> str:
    """``text`` with the body of every rebuilt-table block replaced by its table."""

    def one(m: re.Match) -> str:
        kind, spec = _parse(m.group("spec"), where)
        return m.group(1) + render(kind, spec, base) + m.group(4)

    return BLOCK.sub(one, text)


def rebuild_file(path: str | Path, check: bool = False) -> bool:
    """Rebuild the tables of one markdown file; returns whether its text changed. ``check``: write nothing
    (a stale table is reported by the return value only)."""
    from safemap_geo.utils.io import atomic_write_text

    path = Path(path)
    text = path.read_text(encoding="utf-8")
    new = rebuild_text(text, path.parent, str(path))
    if new != text and not check:
        atomic_write_text(path, new)
    return new != text


def export_study(out: str | Path, folder: str | Path, models: Iterable[str] | None = None) -> list[Path]:
    """Write the per-scene folder of a study output's ``matches_*.npz`` records (``eval.save_matches``),
    after checking that each reproduces its ``report.json`` rows' mAP to 1e-9. With ``models``, only those
    models' runs are written and the folder's other runs stay listed.

    Raises:
        ValueError: no match records, records that disagree with ``report.json``, runs of other scenes.
    """
    import numpy as np

    from safemap_geo.eval.aggregate import load_report
    from safemap_geo.eval.bootstrap import read_match_file, weighted_map
    from safemap_geo.eval.scene_csv import write_scene_folder

    out, keep = Path(out), None if models is None else set(models)
    found = [(f, read_match_file(f)) for f in sorted(out.glob("matches_*.npz"))]
    found = [(f, r) for f, r in found if keep is None or r["meta"].get("model") in keep]
    if not found:
        raise ValueError(f"{out}: no matches_*.npz of the models asked for (eval.save_matches=true)")
    report = out / "report.json"
    mAP = {
        (r["model"], r["condition"], r.get("seed")): r["mAP"]
        for r in (load_report(report)["results"] if report.is_file() else [])
    }
    for f, run in found:
        for name, rec in run["records"].items():
            want = mAP.get((run["meta"].get("model"), name, run["meta"].get("seed")))
            got = float(weighted_map(rec, np.ones(len(run["keys"])))[0])
            if want is not None and abs(want - got) > 1e-9:
                raise ValueError(f"{f}: {name} gives mAP {got:.6f}, report.json {want:.6f}: stale records")
    return write_scene_folder(folder, [r for _, r in found], keep_others=keep is not None)
