import json

import pytest
import torch
from tiny_models import TINY_SAFEMAP_TRAIN

from safemap_geo.lit.evaluation import load_trained, resolve_eval_checkpoint

CAMS = ["CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_FRONT_LEFT", "CAM_BACK", "CAM_BACK_LEFT", "CAM_BACK_RIGHT"]


@pytest.mark.slow
def test_eval_writes_report_rows_and_pictures(trained_run, tmp_path, run_cli):
    out = tmp_path / "eval"
    run_cli(
        "safemap_geo.cli.evaluate",
        f"ckpt_path={trained_run}",
        f"hydra.run.dir={out}",
        "eval.conditions=[full,missing,random:2,corruption:fog:easy]",
        "eval.num_vis=2",
    )
    report = json.loads((out / "report.json").read_text())
    rows = report["results"]
    assert [r["condition"] for r in rows] == [
        "full",
        *(f"missing:{c}" for c in CAMS),
        "random:2",
        "corruption:fog:easy",
    ]
    for r in rows:
        assert r["model"] == "tiny"  # the checkpoint's model_name
        assert 0.0 <= r["mAP"] <= 1.0
        assert set(r["AP"]) == {"divider", "ped_crossing", "boundary"}
        assert r["num_samples"] == 4 and r["step"] == 2
        assert r["data_seed"] == 42  # eval.yaml's data.seed: the benchmark's scenes
        assert (r["split"], r["checkpoint"]) == (
            "test",
            "best",
        )  # defaults: the test split, the run's best.ckpt
    assert "tiny" in report["summary"]
    md = (out / "report.md").read_text()
    assert "missing:CAM_BACK" in md
    for png in (
        "report_missing_views.png",
        "report_random_k.png",
        "report_corruptions.png",
        "bev_tiny_full_0.png",
        "bev_tiny_full_1.png",
        "bev_tiny_missing_CAM_BACK_0.png",
        "bev_tiny_corruption_fog_easy_1.png",
    ):
        assert (out / png).stat().st_size > 1000, png
        assert png.startswith("report_") or f"![{png}]({png})" in md  # BEV pictures per condition, embedded
    assert not (out / "bev_tiny_full_2.png").exists()

    # a second model into the same run dir: rows appended, mCE against the first report as the CE reference
    baseline = tmp_path / "baseline_report.json"
    baseline.write_text((out / "report.json").read_text())
    run_cli(
        "safemap_geo.cli.evaluate",
        f"ckpt_path={trained_run}/checkpoints/last.ckpt",
        f"hydra.run.dir={out}",
        "model_name=other",
        "eval.conditions=[full,corruption:fog:easy]",
        f"eval.baseline_report={baseline}",
        "eval.num_vis=0",
        "data.test_size=2",
    )  # a data override merged onto the saved data config
    report = json.loads((out / "report.json").read_text())
    models = [r["model"] for r in report["results"]]
    assert models.count("tiny") == 9 and models.count("other") == 2
    assert {r["num_samples"] for r in report["results"] if r["model"] == "other"} == {2}
    assert {r["checkpoint"] for r in report["results"] if r["model"] == "other"} == {"last"}
    assert (
        "Scored on: tiny: split `test` (data seed 42), checkpoint `best` (step 2); "
        "other: split `test` (data seed 42), checkpoint `last`" in (out / "report.md").read_text()
    )
    assert report["summary"]["other"]["corruption_mCE"] is not None
    # each scoring records the machine it computed on beside the report
    scorings = json.loads((out / "environment.json").read_text())
    assert [(e["evaluation"], e["checkpoint"], e["split"]) for e in scorings] == [
        ("tiny", "best", "test"),
        ("other", "last", "test"),
    ]
    assert all(e["cpu_capability"] and e["torch_threads"] >= 1 for e in scorings)


@pytest.mark.slow
def test_eval_without_checkpoint_is_a_clear_error(run_cli):
    proc = run_cli(
        "safemap_geo.cli.evaluate", "hydra.run.dir=/tmp/safemap-eval-should-not-exist", check=False
    )
    assert proc.returncode != 0
    assert "ckpt_path is required" in proc.stderr


@pytest.mark.slow
def test_a_previous_frame_ablation_on_single_frames_is_a_clear_error(trained_run, tmp_path, run_cli):
    proc = run_cli(
        "safemap_geo.cli.evaluate",
        f"ckpt_path={trained_run}",
        f"hydra.run.dir={tmp_path / 'eval'}",
        "eval.conditions=[full]",
        "eval.previous_frame=blank",
        check=False,
    )
    assert proc.returncode != 0  # a ValueError: one line without HYDRA_FULL_ERROR (tests/cli/test_errors.py)
    assert "ValueError: eval.previous_frame=blank needs sequence data" in proc.stderr


def test_checkpoint_errors(tmp_path):
    with pytest.raises(ValueError, match="ckpt_path is required"):
        resolve_eval_checkpoint(None)
    with pytest.raises(ValueError, match="no checkpoints/best.ckpt"):
        resolve_eval_checkpoint(tmp_path)
    bad = tmp_path / "bad.ckpt"
    bad.write_bytes(b"\x00garbage")
    with pytest.raises(ValueError, match="not a readable checkpoint"):
        load_trained(bad)
    torch.save({"state_dict": {}}, tmp_path / "foreign.ckpt")
    with pytest.raises(ValueError, match="no saved run config"):
        load_trained(tmp_path / "foreign.ckpt")


@pytest.mark.slow
def test_load_trained_rebuilds_the_trained_network(trained_run):
    model, saved, ckpt = load_trained(trained_run)[1:4]
    assert not model.training
    assert saved.model_name == "tiny" and ckpt["global_step"] == 2
    assert type(model).__name__ == "MapTRLite" and model.num_vec == 10


@pytest.mark.slow
def test_disable_gpvr_needs_a_safemap_checkpoint_and_switches_the_reconstruction_off(
    trained_run, tmp_path, run_cli, tiny_train_overrides
):
    proc = run_cli(
        "safemap_geo.cli.evaluate",
        f"ckpt_path={trained_run}",
        f"hydra.run.dir={tmp_path / 'a'}",
        "eval.disable_gpvr=true",
        check=False,
    )
    assert proc.returncode != 0 and "not a SafeMap checkpoint with G-PVR" in proc.stderr + proc.stdout
    run = tmp_path / "safemap"
    run_cli(
        "safemap_geo.cli.train",
        *tiny_train_overrides,
        *TINY_SAFEMAP_TRAIN,
        f"hydra.run.dir={run}",
    )
    out = tmp_path / "eval"
    common = (
        "eval.conditions=[missing:CAM_FRONT]",
        "eval.num_vis=0",
        f"hydra.run.dir={out}",
        f"ckpt_path={run}",
    )
    for flag, name in (("false", "with-gpvr"), ("true", "no-gpvr")):
        proc = run_cli(
            "safemap_geo.cli.evaluate",
            *common,
            f"model_name={name}",
            f"eval.disable_gpvr={flag}",
            f"eval.reconstruction={flag == 'false'}",
        )  # G-PVR's R^2 where it is on
        assert ("G-PVR switched off" in proc.stdout + proc.stderr) == (flag == "true")
    rows = json.loads((out / "report.json").read_text())["results"]
    assert sorted(r["model"] for r in rows) == ["no-gpvr", "with-gpvr"]
    quality = json.loads((out / "reconstruction_with-gpvr-s42.json").read_text())
    assert quality["model"] == "with-gpvr" and set(quality["cameras"]) == {*CAMS, "all"}
    assert all(q["r2_gpvr"] <= 1.0 for q in quality["cameras"].values())
    proc = run_cli(
        "safemap_geo.cli.evaluate", *common, "eval.disable_gpvr=true", "eval.reconstruction=true", check=False
    )
    assert (
        proc.returncode != 0
        and "eval.reconstruction: needs a SafeMap checkpoint" in proc.stderr + proc.stdout
    )


@pytest.mark.slow
def test_evaluate_checkpoint_returns_the_predictions_behind_the_report(trained_run, tmp_path):
    import hydra

    from safemap_geo.lit.evaluation import evaluate_checkpoint
    from safemap_geo.utils.paths import config_dir

    overrides = [
        f"ckpt_path={trained_run}",
        f"paths.output_dir={tmp_path}",
        "split=val",
        "data.val_size=2",
        "eval.conditions=[full,missing:CAM_BACK]",
        "eval.num_vis=0",
        "eval.save_matches=true",
    ]
    with hydra.initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        ev = evaluate_checkpoint(hydra.compose("eval", overrides=overrides))
    assert ev.model_name == "tiny" and ev.rig.names == tuple(CAMS) and ev.grid.resolution == 3.0
    assert [r["condition"] for r in ev.report["results"]] == ["full", "missing:CAM_BACK"]
    assert set(ev.result.predictions) == {"full", "missing:CAM_BACK"} and len(ev.result.ground_truths) == 2
    assert [r["mAP"] for r in ev.result.rows] == [r["mAP"] for r in ev.report["results"]]
    assert (tmp_path / "report.json").is_file()
    # eval.save_matches: the match records rescore each condition exactly, for the scene bootstrap
    import numpy as np

    from safemap_geo.eval.bootstrap import read_match_file, weighted_map

    saved = read_match_file(tmp_path / "matches_tiny-s42.npz")  # the training seed
    assert list(saved["records"]) == ["full", "missing:CAM_BACK"]
    assert saved["keys"].tolist() == ev.result.keys and saved["meta"]["split"] == "val"
    assert saved["scenes"].tolist() == [str(k) for k in ev.result.keys]  # SynthRoad: every sample a scene
    for row in ev.report["results"]:
        assert weighted_map(saved["records"][row["condition"]], np.ones(2))[0] == pytest.approx(row["mAP"])


def test_the_scenes_scored_do_not_follow_the_training_seed():
    from omegaconf import OmegaConf

    from safemap_geo.lit.evaluation import check_split, eval_data_config

    saved = OmegaConf.create(
        {
            "data": {
                "_target_": "safemap_geo.data.SynthRoadDataModule",
                "seed": 7,
                "batch_size": 2,
                "test_size": 100,
            }
        }
    )

    def cfg(**data):
        return OmegaConf.create(
            {"split": "test", "eval": {}, "data": {"seed": 42, "test_size": None, **data}}
        )

    assert eval_data_config(saved, cfg()).seed == 42
    assert eval_data_config(saved, cfg(seed=None)).seed == 7  # null: the checkpoint's training seed
    assert eval_data_config(saved, cfg(test_size=5)).test_size == 5
    del saved.data["seed"]  # a data module without a seed gets none
    assert "seed" not in eval_data_config(saved, cfg())
    with pytest.raises(ValueError, match=r"split must be one of \['test', 'val'\], got 'train'"):
        check_split("train")


@pytest.mark.slow
def test_a_checkpoint_saved_under_earlier_class_paths_loads_and_evaluates(trained_run, tmp_path):
    """A run saved when the data module lived at ``safemap_geo.data.datamodule`` (and a fine-tune kept its
    ``model.init_from``) evaluates as it did: the saved targets are rewritten to the current paths."""
    import hydra

    from safemap_geo.lit.evaluation import evaluate_checkpoint, load_trained
    from safemap_geo.lit.trusted import MOVED_TARGETS
    from safemap_geo.utils.paths import config_dir

    ckpt = torch.load(trained_run / "checkpoints" / "last.ckpt", weights_only=False)
    old = "safemap_geo.data.datamodule.SynthRoadDataModule"
    ckpt["run_config"]["data"]["_target_"] = old
    ckpt["run_config"]["model"]["init_from"] = str(tmp_path / "gone.ckpt")  # not followed, not an argument
    path = tmp_path / "old.ckpt"
    torch.save(ckpt, path)
    trained = load_trained(path)
    assert trained.saved.data._target_ == MOVED_TARGETS[old] and "init_from" not in trained.saved.model
    overrides = [f"ckpt_path={path}", f"paths.output_dir={tmp_path / 'eval'}", "split=val", "data.val_size=2"]
    overrides += ["eval.conditions=[full]", "eval.num_vis=0"]
    with hydra.initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        ev = evaluate_checkpoint(hydra.compose("eval", overrides=overrides))
        again = evaluate_checkpoint(
            hydra.compose("eval", overrides=[f"ckpt_path={trained_run}", *overrides[1:]])
        )
    assert [r["mAP"] for r in ev.report["results"]] == [r["mAP"] for r in again.report["results"]]
