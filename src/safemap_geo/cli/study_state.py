"""What a study's output folder says: each stage's state (``safemap-study --status``) and the seed-paired
comparisons of what has finished (``--summary``, ``<out>/comparisons.md``); the stage markers' file names.

Reads only the markers in ``<out>/.done``, the training stages' ``last.ckpt`` step counters,
``<out>/report.json`` and the ``wedge_*.json`` files; runs nothing.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from safemap_geo.cli.study import StudyStage

__all__ = ["marker_path", "study_status", "summarize_study"]


def marker_path(markers: str | os.PathLike | None, name: str) -> str | None:
    """The marker file of stage ``name`` in the folder ``markers`` (None without one)."""
    if markers is None:
        return None
    return os.path.join(os.fspath(markers), "".join(c if c.isalnum() or c in "-_+." else "_" for c in name))


def summarize_study(spec: dict, out: str) -> str:
    """The study's seed-paired comparisons (``compare:``) and its AP by wedge group over seeds, from what
    ``<out>`` holds so far (``report.json``, ``wedge_*.json``), written to ``<out>/comparisons.md``; returns
    the text. A comparison counts the seeds both arms have finished, so a study still running gives a
    partial summary that says how many seeds each line has."""
    import glob
    import json

    from safemap_geo.eval.aggregate import load_report
    from safemap_geo.eval.paired import (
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
            lines.append(
                paired_difference(rows, c["a"], c["b"], c.get("conditions", "missing"), c.get("target"))
            )
    if lines:
        text += "Paired by seed (mAP points; mean ± sample std of the per-seed differences):\n\n"
        text += comparisons_to_markdown(lines)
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
                "± std over seeds):\n\n"
            )
            text += wedge_to_markdown(wedge)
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
    return "\n".join(lines) + f"\n{done} of {len(stages)} stages done ({out})"
