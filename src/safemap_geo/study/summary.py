"""What a study's output folder says: each stage's state (``safemap-study --status``), the seed-paired
comparisons of what has finished (``--summary``, ``<out>/comparisons.md``) and what the study has cost so
far (:mod:`~safemap_geo.study.ledger`).

Reads only the markers in ``<out>/.done``, the training stages' ``last.ckpt`` step counters,
``<out>/report.json``, the ``wedge_*.json`` files, the ``matches_*.npz`` match records
(``eval.save_matches``) and the cost ledger ``<out>/cost.json``; runs nothing.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import TYPE_CHECKING

from safemap_geo.study.ledger import COST_FILE, cost_summary, marker_path

if TYPE_CHECKING:
    from safemap_geo.study.runner import StudyStage

__all__ = ["scene_interval", "study_status", "summarize_study"]

SCENE_REPLICATES = 1000


def scene_interval(
    out: str, comparison: dict, replicates: int = SCENE_REPLICATES, cache: dict | None = None
) -> dict | None:
    """The joint scene bootstrap over seeds (:func:`~safemap_geo.eval.joint_bootstrap.joint_scene_bootstrap`)
    of a :func:`~safemap_geo.eval.paired.paired_difference` from the arms' ``<out>/matches_<arm>-s<seed>.npz``
    records, or None while a seed's record (or a condition) is missing. ``cache`` (one dict for several
    calls) keeps the files read and each record's rescoring.

    Raises:
        ValueError: the records were scored on other scenes (keys, scenes, split or data seed differ), come
            from another reference than the comparison's draw, or do not reproduce the comparison's
            difference from ``report.json`` (stale records).
    """
    from safemap_geo.eval.bootstrap import match_file_name, read_match_file
    from safemap_geo.eval.conditions import parse_condition
    from safemap_geo.eval.joint_bootstrap import joint_scene_bootstrap

    cache = {} if cache is None else cache
    files_read, memo = cache.setdefault("files", {}), cache.setdefault("memo", {})
    a, b, first = [], [], None
    for ref, seed in comparison.get("draws") or [(None, s) for s in comparison["seeds"]]:
        files = [os.path.join(out, match_file_name(comparison[x], seed)) for x in ("a", "b")]
        if not all(os.path.isfile(f) for f in files):
            return None
        for f in files:
            if f not in files_read:
                files_read[f] = read_match_file(f)
            doc = files_read[f]
            if doc["meta"].get("reference") != ref:
                raise ValueError(
                    f"study: {f} comes from reference {doc['meta'].get('reference')}, the report's rows of "
                    f"seed {seed} from {ref}: evaluate again with eval.save_matches=true"
                )
            where = (
                doc["keys"].tolist(),
                doc["scenes"].tolist(),
                *(doc["meta"].get(k) for k in ("split", "data_seed")),
            )
            first = first or (f, where)
            if where != first[1]:
                raise ValueError(
                    f"study: {f} was scored on other scenes than {first[0]} (keys, split or data seed)"
                )
        ra, rb = (files_read[f]["records"] for f in files)
        want = comparison["conditions"]
        names = (
            sorted(n for n in ra if parse_condition(n).kind == want) if isinstance(want, str) else list(want)
        )
        if not names or any(n not in ra or n not in rb for n in names):
            return None
        a.append([ra[n] for n in names])
        b.append([rb[n] for n in names])
    if not a:
        return None
    result = joint_scene_bootstrap(a, b, replicates=replicates, groups=first[1][1], memo=memo)
    if comparison.get("mean") is not None and abs(result["diff"] - comparison["mean"]) > 1e-6:
        raise ValueError(
            f"study: the match records of {comparison['a']} and {comparison['b']} give {result['diff']:+.4f} "
            f"points, report.json {comparison['mean']:+.4f}: they are stale; evaluate again with "
            "eval.save_matches=true"
        )
    return result


def summarize_study(spec: dict, out: str) -> str:
    """The study's seed-paired comparisons (``compare:``) and its AP by wedge group over seeds, from what
    ``<out>`` holds so far (``report.json``, ``wedge_*.json``), written to ``<out>/comparisons.md``; returns
    the text. A comparison counts the seeds both arms have finished, so a study still running gives a
    partial summary that says how many seeds each line has."""
    import glob
    import json

    from safemap_geo.eval.aggregate import load_report
    from safemap_geo.eval.paired import (
        cmap_summary,
        cmap_to_markdown,
        comparisons_to_markdown,
        paired_difference,
        wedge_summary,
        wedge_to_markdown,
    )
    from safemap_geo.utils.io import atomic_open

    path = os.path.join(out, "report.json")
    if not os.path.isfile(path):
        raise ValueError(f"study: no {path} yet (no evaluation has finished)")
    rows = load_report(path)["results"]
    models = {r["model"] for r in rows}
    lines, text = [], f"# Study summary ({out})\n\n"
    for c in spec.get("compare") or []:
        if {c["a"], c["b"]} <= models:
            line = paired_difference(rows, c["a"], c["b"], c.get("conditions", "missing"), c.get("target"))
            lines.append({**line, "label": c.get("label")})
    cache: dict = {}
    for c in lines:
        c["scene"] = scene_interval(out, c, cache=cache)
    if lines:
        text += (
            "Paired by draw (reference and training seed; mAP points; mean ± sample std of the per-seed "
            "differences):\n\n"
        )
        text += comparisons_to_markdown(lines)
        if any(c["scene"] for c in lines):
            text += (
                "\nseeds and scenes, 95 %: mean ± t(n-1) x sqrt(seed std^2 / n + scene variance), the scene "
                f"variance from a joint bootstrap ({SCENE_REPLICATES} draws of the test scenes with "
                "replacement, each draw applied to both arms and every seed; eval/joint_bootstrap.py, "
                "docs/eval.md); one seed: the percentile interval of its paired scene bootstrap. '-': an "
                "arm's match records are missing.\n"
            )
    docs = []
    for f in sorted(glob.glob(os.path.join(out, "wedge_*.json"))):
        try:
            with open(f) as fh:
                docs.append(json.load(fh))
        except json.JSONDecodeError as exc:
            raise ValueError(f"study: {f} is not valid JSON ({exc})") from None
    for kind in ("missing", "persistent"):
        wedge = wedge_summary(docs, kind)
        if wedge:
            text += (
                f"\nAP by wedge group under {kind}:<CAM> (cameras weighted by their GT instances, mAP %, "
                "± std over seeds; n: mean GT instances per condition):\n\n"
            )
            text += wedge_to_markdown(wedge)
    cmap = cmap_summary(rows)
    if cmap:
        text += (
            "\nTemporal consistency, full views (MapTracker's C-mAP, every model's predictions tracked "
            "post hoc; mean ± std over seeds, %):\n\n" + cmap_to_markdown(cmap)
        )
    cost = cost_summary(out)
    if cost:
        text += (
            f"\nWhat the study has spent so far ({COST_FILE}; core-h: wall time x the stage's threads, every "
            "part of a stopped and resumed stage included):\n\n" + cost
        )
    with atomic_open(os.path.join(out, "comparisons.md"), "w") as fh:
        fh.write(text)
    return text


def study_status(stages: Sequence[StudyStage], out: str) -> str:
    """One line per stage: ``done`` (its marker in ``<out>/.done``), ``at step N`` (a
    training stage with a ``last.ckpt`` but no marker: an interrupted or running training) or ``pending``;
    then the counts. Reads only markers and the checkpoints' step counters."""
    from safemap_geo.lit.checkpoint import load_checkpoint

    markers, lines, done = os.path.join(out, ".done"), [], 0
    for s in stages:
        marker = marker_path(markers, s.name)
        if marker and os.path.isfile(marker):
            state, done = "done", done + 1
        else:
            state = "pending"
            run = next(
                (o.split("=", 1)[1] for o in s.stage.overrides if o.startswith("hydra.run.dir=")), None
            )
            last = (
                os.path.join(run, "checkpoints", "last.ckpt") if run and s.name.startswith("train") else None
            )
            if last and os.path.isfile(last):
                try:
                    state = f"at step {int(load_checkpoint(last).get('global_step', 0))}"
                except ValueError as exc:
                    state = f"unreadable last.ckpt ({exc})"
        lines.append(f"{state:>14s}  {s.name}")
    text = "\n".join(lines) + f"\n{done} of {len(stages)} stages done ({out})"
    cost = cost_summary(out)
    return text + (f"\n\nspent so far ({COST_FILE}):\n\n{cost}" if cost else "")
