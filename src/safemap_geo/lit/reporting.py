"""Reports of ``safemap-eval`` and ``safemap-report``: rows -> report.json/md/csv, plots, BEV pictures.

Tables, summaries (mRR, mCE) and plots are the evaluator's (:mod:`safemap_geo.eval.report`); this module
decides which rows go into a run directory's report (merging with rows of other models already there), which
baseline the corruption errors refer to, and draws GT-vs-prediction BEV pictures.
"""

from __future__ import annotations

import contextlib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

from safemap_geo.eval import report as ev
from safemap_geo.geometry.bev_grid import BevGrid
from safemap_geo.utils.environment import record_evaluation
from safemap_geo.utils.logging import get_logger

__all__ = ["baseline_rows", "gather_directory", "merge_rows", "plot_samples", "write_eval_outputs"]

log = get_logger(__name__)


def merge_rows(
    existing: Sequence[Mapping[str, Any]], new: Sequence[Mapping[str, Any]]
) -> list[dict[str, Any]]:
    """``existing`` rows minus those of the runs in ``new``, then ``new``; a run is (model, seed, reference).

    Re-evaluating a model replaces its rows; rows of the same model trained with another ``seed``, or
    fine-tuned from another ``reference`` (another draw), are kept, so one report pools the seeds and draws
    of a model (the summaries average and pair them). A missing seed or reference (older reports) matches
    any: such a row is replaced by any new row of its model, and a new row without them replaces them all.
    """
    new_runs: dict[str, set] = {}
    for r in new:
        new_runs.setdefault(r["model"], set()).add((r.get("seed"), r.get("reference")))

    def same(a: Any, b: Any) -> bool:
        return a is None or b is None or a == b

    def replaced(r: Mapping[str, Any]) -> bool:
        runs = new_runs.get(r["model"], ())
        return any(same(r.get("seed"), s) and same(r.get("reference"), ref) for s, ref in runs)

    return [dict(r) for r in existing if not replaced(r)] + [dict(r) for r in new]


@contextlib.contextmanager
def _report_lock(out_dir: Path):
    """Exclusive lock on ``<out_dir>/.report.lock`` while a report is read, merged and rewritten, so
    evaluations running in parallel into one folder (a joblib sweep) do not drop each other's rows. No-op
    without fcntl."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - Windows
        yield
        return
    with open(out_dir / ".report.lock", "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def baseline_rows(path: str | Path, model: str = ev.BASELINE) -> list[dict[str, Any]]:
    """The rows of the CE reference model in a baseline ``report.json``, labelled ``baseline``.

    Takes the rows of ``model``; a report holding a single model is taken whatever its name.

    Raises:
        ValueError: unreadable report, or several models none of which is ``model``.
    """
    rows = ev.load_report(path)["results"]
    models = list(dict.fromkeys(r["model"] for r in rows))
    if model in models:
        chosen = [r for r in rows if r["model"] == model]
    elif len(models) == 1:
        chosen = rows
    else:
        raise ValueError(f"eval.baseline_report={path}: holds models {models}, none named {model!r}")
    return [{**r, "model": ev.BASELINE} for r in chosen]


def plot_samples(
    ground_truths: Sequence[Mapping[str, Any]],
    predictions: Sequence[Mapping[str, Any]],
    out_dir: Path,
    stem: str,
    grid: BevGrid,
    score_threshold: float = 0.3,
    titles: Sequence[str] | None = None,
) -> list[Path]:
    """One PNG per sample: GT (left) and predictions above ``score_threshold`` (right), BEV, metres."""
    from safemap_geo.viz.bev import bev_comparison_figure

    window = (grid.x_range, grid.y_range)
    paths = []
    for i, (gt, pred) in enumerate(zip(ground_truths, predictions)):
        fig = bev_comparison_figure(
            gt, pred, window, score_threshold, titles[i] if titles is not None else ""
        )
        path = out_dir / f"{stem}_{i}.png"
        fig.savefig(path)
        paths.append(path)
    return paths


def _embed_pictures(out_dir: Path) -> None:
    """Append a "BEV pictures" section to ``out_dir/report.md``: every ``bev_<model>_<condition>_<k>.png``
    there."""
    from safemap_geo.utils.io import atomic_write_text

    md = out_dir / "report.md"
    pictures = sorted(out_dir.glob("bev_*.png"))
    if not md.is_file() or not pictures:
        return
    text = md.read_text().split("\n## BEV pictures")[0].rstrip("\n")
    groups: dict[str, list[str]] = {}
    for p in pictures:
        groups.setdefault(p.stem.rsplit("_", 1)[0].removeprefix("bev_"), []).append(p.name)
    lines = [
        "",
        "## BEV pictures",
        "",
        "Ground truth (left) and predictions (right), per model and condition.",
        "",
    ]
    for group, names in groups.items():
        lines += [f"### {group}", "", " ".join(f"![{n}]({n})" for n in names), ""]
    atomic_write_text(md, text + "\n" + "\n".join(lines))


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name)


def _check_one_scene_set(
    rows: Sequence[Mapping[str, Any]], new: Sequence[Mapping[str, Any]], where: str
) -> None:
    """Refuse rows scored on the scenes of different data seeds (rows without ``data_seed`` go unchecked)."""
    scenes = {r["data_seed"] for r in rows if r.get("data_seed") is not None}
    mine = new[0].get("data_seed") if new else None
    if len(scenes) > 1:
        raise ValueError(
            f"{where} rows scored on the scenes of data seed {sorted(scenes - {mine})}, these on data seed "
            f"{mine}: one report compares models on the same scenes; evaluate with that data.seed, write to "
            "another directory (hydra.run.dir) or set eval.append=false"
        )


def write_eval_outputs(
    result: Any,
    model_name: str,
    out_dir: Path,
    grid: BevGrid,
    eval_cfg: Mapping[str, Any],
    extra: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Write ``report.json`` / ``report.md`` / ``report.csv``, the plots and the BEV pictures into
    ``out_dir``, and append this scoring's machine (model name, ``extra``, the environment) to
    ``out_dir/environment.json``.

    Args:
        result: a :class:`~safemap_geo.lit.benchmark.BenchmarkResult`.
        model_name: the label of this model's rows.
        out_dir: the run directory.
        grid: the map window (picture limits).
        eval_cfg: the ``eval`` config node (``append``, ``baseline_report``, ``num_vis``,
            ``vis_score_threshold``).
        extra: keys added to every row (e.g. ``split``, ``step``).

    Returns:
        The report as written: ``{"results": rows, "summary": {...}, "files": {...}}``.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = [{"model": model_name, **r, **(extra or {})} for r in result.rows]
    with _report_lock(out_dir):
        existing: list[dict[str, Any]] = []
        if eval_cfg.get("append", True) and (out_dir / "report.json").is_file():
            existing = ev.load_report(out_dir / "report.json")["results"]
        splits = {r.get("split") for r in existing + rows if r.get("split") is not None}
        if len(splits) > 1:
            raise ValueError(
                f"{out_dir / 'report.json'} holds rows of split "
                f"{sorted(str(s) for s in splits - {rows[0].get('split')})}"
                f", these are split {rows[0].get('split')!r}: one report compares one split; write to "
                "another directory (hydra.run.dir) or set eval.append=false"
            )
        all_rows = merge_rows(existing, rows)  # a model re-scored on other scenes replaces its old rows
        _check_one_scene_set(all_rows, rows, f"{out_dir / 'report.json'} holds")
        summary_rows = all_rows
        if eval_cfg.get("baseline_report"):
            base = baseline_rows(eval_cfg["baseline_report"])
            _check_one_scene_set(base + rows, rows, f"eval.baseline_report={eval_cfg['baseline_report']} has")
            summary_rows = [r for r in all_rows if r["model"] != ev.BASELINE] + base
        summary = ev.summarize(summary_rows)
        files = ev.write_report(all_rows, out_dir, summary=summary, plots=True)
        record_evaluation(out_dir, {"evaluation": model_name, **(extra or {})})  # the machine of these rows
    num_vis = int(eval_cfg.get("num_vis", 0) or 0)
    if (
        num_vis > 0
    ):  # prediction-vs-GT pictures of the first samples under every condition, embedded in report.md
        n = min(num_vis, len(result.ground_truths))
        files["bev"] = []
        for cond, preds in result.predictions.items():
            titles = [f"{model_name}, {cond}, sample {k}" for k in result.keys[:n]]
            files["bev"] += plot_samples(
                result.ground_truths[:n],
                preds[:n],
                out_dir,
                f"bev_{_safe(model_name)}_{_safe(cond)}",
                grid,
                float(eval_cfg.get("vis_score_threshold", 0.3)),
                titles,
            )
        _embed_pictures(out_dir)
    print(ev.rows_to_markdown(rows))
    if model_name in summary:
        print(ev.summary_to_markdown({model_name: summary[model_name]}))
    log.info("wrote %s", ", ".join(str(p) for p in files.values() if not isinstance(p, list)))
    return {"results": all_rows, "summary": summary, "files": files}


def _run_overrides(run_dir: Path) -> list[str]:
    path = run_dir / ".hydra" / "overrides.yaml"
    if not path.is_file():
        return []
    data = yaml.safe_load(path.read_text()) or []
    return [str(o) for o in data if not str(o).startswith("hydra.")]


def gather_directory(directory: Path, out: Path, stem: str = "summary") -> Path:
    """Gather every ``report.json`` under ``directory`` into ``<out>/<stem>.{json,md,csv}`` + plots.

    When several runs report the same model name (a sweep), each run's rows are labelled
    ``<model> [<the overrides that differ between runs>]`` (from the run's ``.hydra/overrides.yaml``, or the
    run folder when there are none), so different configurations are not averaged together.

    Returns:
        The markdown path.
    """
    rows = ev.gather_reports(directory)
    if not rows:
        raise ValueError(f"no report.json under {directory}")
    runs_per_model: dict[str, set[str]] = {}
    for r in rows:
        runs_per_model.setdefault(r["model"], set()).add(r["run"])
    overrides = {run: _run_overrides(directory / run) for run in {r["run"] for r in rows}}
    common = {
        m: set.intersection(*(set(overrides[run]) for run in runs)) for m, runs in runs_per_model.items()
    }
    for r in rows:
        if len(runs_per_model[r["model"]]) > 1:
            differing = [o for o in overrides[r["run"]] if o not in common[r["model"]]]
            r["model"] = f"{r['model']} [{' '.join(differing) if differing else r['run']}]"
    files = ev.write_report(rows, out, stem=stem, plots=True)
    return files["md"]
