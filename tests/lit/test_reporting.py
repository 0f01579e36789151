import json

import numpy as np
import pytest

from safemap_geo.geometry.bev_grid import BevGrid
from safemap_geo.lit.benchmark import BenchmarkResult
from safemap_geo.lit.reporting import baseline_rows, merge_rows, plot_samples, write_eval_outputs

AP = {"divider": 0.5, "ped_crossing": 0.5, "boundary": 0.5}


def _row(model, cond, m=0.5):
    return {"model": model, "condition": cond, "mAP": m, "AP": AP}


def test_merge_replaces_the_models_rows():
    old = [_row("a", "full"), _row("b", "full"), _row("a", "missing:X")]
    new = [_row("a", "full", 0.9)]
    merged = merge_rows(old, new)
    assert [(r["model"], r["mAP"]) for r in merged] == [("b", 0.5), ("a", 0.9)]


def test_baseline_rows(tmp_path):
    p = tmp_path / "r.json"
    p.write_text(json.dumps({"results": [_row("maptr", "full")], "summary": {}}))
    assert baseline_rows(p)[0]["model"] == "baseline"
    p.write_text(json.dumps({"results": [_row("x", "full"), _row("y", "full")], "summary": {}}))
    with pytest.raises(ValueError, match="none named 'baseline'"):
        baseline_rows(p)


def test_write_eval_outputs_appends_and_draws(tmp_path, capsys):
    line = np.stack([np.linspace(-20, 20, 5), np.zeros(5)], 1)
    pred = {"pts": np.stack([line]), "labels": np.array([0]), "scores": np.array([0.8])}
    gt = {"pts": [line], "labels": np.array([0])}
    result = BenchmarkResult(
        rows=[{"condition": "full", "mAP": 1.0, "AP": AP}],
        predictions={"full": [pred, pred]},
        ground_truths=[gt, gt],
        keys=[3, 4],
    )
    (tmp_path / "report.json").write_text(json.dumps({"results": [_row("other", "full")], "summary": {}}))
    cfg = {"append": True, "num_vis": 1, "vis_score_threshold": 0.3, "baseline_report": None}
    out = write_eval_outputs(result, "safemap", tmp_path, BevGrid(), cfg, extra={"split": "val"})
    assert [r["model"] for r in out["results"]] == ["other", "safemap"]
    saved = json.loads((tmp_path / "report.json").read_text())
    assert saved["results"][1]["split"] == "val" and set(saved["summary"]) == {"other", "safemap"}
    assert (tmp_path / "bev_safemap_full_0.png").is_file() and not (
        tmp_path / "bev_safemap_full_1.png"
    ).exists()
    md = (tmp_path / "report.md").read_text()
    assert "## BEV pictures" in md and "![bev_safemap_full_0.png](bev_safemap_full_0.png)" in md
    assert "safemap" in capsys.readouterr().out


def test_plot_samples(tmp_path):
    line = np.stack([np.linspace(-20, 20, 5), np.zeros(5)], 1)
    paths = plot_samples(
        [{"pts": [line], "labels": [1]}],
        [{"pts": [line], "labels": [1], "scores": [0.1]}],
        tmp_path,
        "x",
        BevGrid(),
        titles=["t"],
    )
    assert paths == [tmp_path / "x_0.png"] and paths[0].stat().st_size > 1000


def test_merge_keeps_other_seeds_of_a_model():
    old = [{**_row("a", "full", 0.4), "seed": 0}, {**_row("a", "full", 0.5), "seed": 1}]
    merged = merge_rows(old, [{**_row("a", "full", 0.6), "seed": 1}])
    assert sorted((r["seed"], r["mAP"]) for r in merged) == [(0, 0.4), (1, 0.6)]


@pytest.mark.slow
def test_parallel_writers_into_one_report_keep_every_row(tmp_path):
    """Evaluations writing into one folder at once (a joblib sweep): the lock keeps every model's rows."""
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    procs = [ctx.Process(target=_write_one, args=(str(tmp_path), f"m{i}")) for i in range(3)]
    for p in procs:
        p.start()
    for p in procs:
        # no wall-clock bound: on a loaded machine importing torch and matplotlib alone can take minutes
        p.join()
        assert p.exitcode == 0
    rows = json.loads((tmp_path / "report.json").read_text())["results"]
    assert sorted(r["model"] for r in rows) == ["m0", "m1", "m2"]


def _write_one(out_dir, model):
    from pathlib import Path
    from types import SimpleNamespace

    result = SimpleNamespace(
        rows=[{"condition": "full", "mAP": 0.5, "AP": AP}], predictions={}, ground_truths=[], keys=[]
    )
    write_eval_outputs(result, model, Path(out_dir), BevGrid((-30, 30), (-15, 15), 1.2), {"num_vis": 0})


def test_merge_replaces_seedless_rows_of_a_model():
    old = [_row("a", "full", 0.4), {**_row("b", "full", 0.5), "seed": 3}]
    merged = merge_rows(old, [{**_row("a", "full", 0.6), "seed": 42}])
    assert sorted((r["model"], r.get("seed"), r["mAP"]) for r in merged) == [("a", 42, 0.6), ("b", 3, 0.5)]
    merged = merge_rows(merged + [{**_row("a", "full", 0.7), "seed": 1}], [_row("a", "full", 0.9)])
    assert sorted((r["model"], r.get("seed"), r["mAP"]) for r in merged) == [("a", None, 0.9), ("b", 3, 0.5)]


def test_merge_keeps_the_rows_of_another_draw():
    """One model and seed fine-tuned from two references are two runs: neither replaces the other, and
    re-evaluating one replaces only its own rows."""
    old = [{**_row("a", "full", 0.4), "seed": 0, "reference": "r1"}]
    merged = merge_rows(old, [{**_row("a", "full", 0.5), "seed": 0, "reference": "r2"}])
    assert sorted((r["reference"], r["mAP"]) for r in merged) == [("r1", 0.4), ("r2", 0.5)]
    merged = merge_rows(merged, [{**_row("a", "full", 0.6), "seed": 0, "reference": "r1"}])
    assert sorted((r["reference"], r["mAP"]) for r in merged) == [("r1", 0.6), ("r2", 0.5)]
    # a row without a reference (an older report) is replaced by the new run of its model and seed
    merged = merge_rows(
        [{**_row("a", "full", 0.1), "seed": 0}], [{**_row("a", "full", 0.2), "seed": 0, "reference": "r1"}]
    )
    assert [(r.get("reference"), r["mAP"]) for r in merged] == [("r1", 0.2)]


def test_report_names_split_and_checkpoint_and_refuses_mixing_splits(tmp_path):
    from types import SimpleNamespace

    grid = BevGrid((-30, 30), (-15, 15), 1.2)
    result = SimpleNamespace(
        rows=[{"condition": "full", "mAP": 0.5, "AP": AP}], predictions={}, ground_truths=[], keys=[]
    )
    write_eval_outputs(
        result, "a", tmp_path, grid, {"num_vis": 0}, extra={"split": "test", "checkpoint": "last", "step": 9}
    )
    md = (tmp_path / "report.md").read_text()
    assert "Scored on: a: split `test`, checkpoint `last` (step 9)." in md
    with pytest.raises(ValueError, match="one report compares one split"):
        write_eval_outputs(
            result, "b", tmp_path, grid, {"num_vis": 0}, extra={"split": "val", "checkpoint": "best"}
        )
    assert [r["model"] for r in json.loads((tmp_path / "report.json").read_text())["results"]] == ["a"]


def test_report_names_the_scenes_and_refuses_mixing_data_seeds(tmp_path):
    from types import SimpleNamespace

    grid = BevGrid((-30, 30), (-15, 15), 1.2)
    result = SimpleNamespace(
        rows=[{"condition": "full", "mAP": 0.5, "AP": AP}], predictions={}, ground_truths=[], keys=[]
    )
    test = {"split": "test", "checkpoint": "last", "step": 9}
    write_eval_outputs(result, "a", tmp_path, grid, {"num_vis": 0}, extra={**test, "data_seed": 42})
    write_eval_outputs(result, "old", tmp_path, grid, {"num_vis": 0}, extra=test)  # a row from before the key
    md = (tmp_path / "report.md").read_text()
    assert "a: split `test` (data seed 42), checkpoint `last` (step 9)" in md
    with pytest.raises(ValueError, match=r"data seed \[42\], these on data seed 0: one report compares"):
        write_eval_outputs(result, "b", tmp_path, grid, {"num_vis": 0}, extra={**test, "data_seed": 0})
    assert [r["model"] for r in json.loads((tmp_path / "report.json").read_text())["results"]] == ["a", "old"]
    # a model re-scored on other scenes replaces its own rows; a baseline report on other scenes is refused
    alone = tmp_path / "alone"
    write_eval_outputs(result, "a", alone, grid, {"num_vis": 0}, extra={**test, "data_seed": 42})
    write_eval_outputs(result, "a", alone, grid, {"num_vis": 0}, extra={**test, "data_seed": 0})
    assert [r["data_seed"] for r in json.loads((alone / "report.json").read_text())["results"]] == [0]
    with pytest.raises(
        ValueError, match=r"eval.baseline_report=.* has rows scored on the scenes of data seed"
    ):
        write_eval_outputs(
            result,
            "b",
            tmp_path / "other",
            grid,
            {"num_vis": 0, "baseline_report": str(alone / "report.json")},
            extra={**test, "data_seed": 42},
        )
