import json
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from omegaconf import OmegaConf

from safemap_geo.lit.builders import check_config
from safemap_geo.utils.paths import config_dir

CONF = config_dir()
EXPERIMENTS = sorted(p.stem for p in (CONF / "experiment").glob("*.yaml"))


def _compose(name, overrides=()):
    GlobalHydra.instance().clear()
    with initialize_config_dir(str(CONF), version_base="1.3"):
        return compose(name, overrides=list(overrides), return_hydra_config=True)


@pytest.mark.parametrize("experiment", EXPERIMENTS)
def test_every_experiment_composes_and_builds_targets(experiment):
    cfg = _compose("train", [f"experiment={experiment}"])
    check_config(cfg)
    assert cfg.model._target_ and cfg.data._target_ and cfg.trainer._target_
    # interpolations resolve (except Hydra's runtime nodes, resolved only inside a run)
    container = OmegaConf.to_container(cfg.data, resolve=True)
    assert container["image_size"] == list(cfg.data.image_size)
    assert cfg.model.num_pts == cfg.module.num_pts


def test_demo_and_reference_shapes():
    demo = _compose("train", ["experiment=demo"])
    assert demo.hydra.run.dir == "runs/demo/baseline"
    ref = _compose("train", ["experiment=reference"])
    assert ref.trainer.max_steps > demo.trainer.max_steps
    mask = _compose("train", ["experiment=demo_maskaug"])
    assert mask.model_name == "baseline+maskaug" and mask.module.view_masking.prob > 0


@pytest.mark.parametrize(
    "overrides",
    [
        ["trainer=ddp_cpu"],
        ["hparams_search=lr_wd"],
        ["hydra/launcher=joblib"],
        ["hydra/launcher=joblib_cpu"],
        ["logger=csv"],
    ],
)
def test_groups_compose(overrides):
    cfg = _compose("train", overrides)
    if overrides == ["trainer=ddp_cpu"]:
        assert cfg.trainer.devices == 2 and cfg.trainer.strategy.process_group_backend == "gloo"
        assert cfg.trainer.num_nodes == 1
    if "hydra/launcher=joblib_cpu" in overrides:
        assert "JoblibLauncher" in cfg.hydra.launcher._target_ and cfg.hydra.launcher.n_jobs == 2
    if overrides == ["hparams_search=lr_wd"]:
        assert "optimizer.lr" in cfg.hydra.sweeper.params


def test_eval_config_composes():
    cfg = _compose("eval", ["ckpt_path=x"])
    assert list(cfg.eval.conditions) == ["full", "missing"]
    assert cfg.eval.baseline_report is None


@pytest.mark.parametrize(
    "override,match",
    [
        ("data.batch_size=-2", "data.batch_size"),
        ("data.image_size=[0,64]", "data.image_size"),
        ("seed=-1", "seed"),
        ("optimizer.lr=0", "optimizer.lr"),
        ("data.num_workers=-1", "data.num_workers"),
        # values of features that are off are checked too
        ("module.view_masking.k=6", "module.view_masking.k=6 leaves no view"),
        ("module.view_masking.prob=2", "prob"),
        ("eval_after.conditions=[full,missing:CAM_NOPE]", "eval_after.conditions"),
        ("eval_after.split=train", "eval_after.split"),
        ("scheduler.min_lr_ratio=2", "scheduler.min_lr_ratio"),
        ("callbacks.model_checkpoint.every_n_train_steps=-5", "every_n_train_steps"),
        ("module.nonfinite_loss=ignore", "module.nonfinite_loss"),
        ("trainer.max_steps=-3", "trainer.max_steps"),
    ],
)
def test_bad_values_raise_naming_the_key(override, match):
    with pytest.raises(ValueError, match=match):
        check_config(_compose("train", [override]))


@pytest.mark.slow
def test_fast_dev_run_through_the_cli(tmp_path, run_cli, tiny_train_overrides):
    proc = run_cli(
        "safemap_geo.cli.train",
        *tiny_train_overrides,
        "trainer.fast_dev_run=true",
        f"hydra.run.dir={tmp_path}",
    )
    log = proc.stdout + proc.stderr
    assert "global step 1" in log
    assert (tmp_path / ".hydra" / "config.yaml").is_file()


@pytest.mark.slow
def test_trained_run_writes_best_and_last(trained_run):
    ckpts = trained_run / "checkpoints"
    assert sorted(p.name for p in ckpts.iterdir()) == ["best.ckpt", "last.ckpt"]
    ckpt = torch.load(ckpts / "last.ckpt", map_location="cpu", weights_only=True)
    assert ckpt["global_step"] == 2
    assert ckpt["run_config"]["model_name"] == "tiny"
    assert ckpt["run_config"]["model"]["_target_"] == "safemap_geo.models.MapTRLite"
    metrics = (trained_run / "csv" / "version_0" / "metrics.csv").read_text()
    assert "val/mAP" in metrics and "train/loss" in metrics
    (start,) = json.loads((trained_run / "environment.json").read_text())  # the machine setting it ran on
    assert start["start_step"] == 0 and start["torch"] == torch.__version__
    assert start["cpu_capability"] and start["torch_threads"] >= 1


@pytest.mark.slow
def test_resume_after_crash_continues_from_checkpoint(tmp_path, run_cli, tiny_train_overrides):
    run = [*tiny_train_overrides, "trainer.val_check_interval=2", f"hydra.run.dir={tmp_path}"]
    crash = ["+callbacks.crash._target_=crash_callback.CrashAfterStep", "+callbacks.crash.step=3"]
    here = str(Path(__file__).parent)
    proc = run_cli(
        "safemap_geo.cli.train", *run, "trainer.max_steps=100", *crash, extra_pythonpath=here, check=False
    )
    assert proc.returncode == 17, proc.stderr[-3000:]
    last = tmp_path / "checkpoints" / "last.ckpt"
    assert torch.load(last, map_location="cpu", weights_only=True)["global_step"] == 2
    assert not list((tmp_path / "checkpoints").glob("*.tmp"))

    proc = run_cli("safemap_geo.cli.train", *run, "trainer.max_steps=4", "ckpt_path=last")
    assert "resuming from" in proc.stdout + proc.stderr
    ckpt = torch.load(last, map_location="cpu", weights_only=True)
    assert ckpt["global_step"] == 4
    # AdamW's own step counter: 4 only if the optimiser state of the first 2 steps was restored
    assert {float(s["step"]) for s in ckpt["optimizer_states"][0]["state"].values()} == {4.0}
    assert ckpt["lr_schedulers"][0]["last_epoch"] == 4
    # the crashed run planned 100 steps; the resumed run's schedule spans its own 4
    assert ckpt["lr_schedulers"][0]["lr_lambdas"][0]["total_steps"] == 4
    assert "the checkpoint's schedule spans 100 steps, this run 4" in proc.stdout + proc.stderr
    starts = json.loads((tmp_path / "environment.json").read_text())
    assert [s["start_step"] for s in starts] == [0, 2]  # the fresh start, then the resume at step 2
    assert "on another setting" not in proc.stdout + proc.stderr
    resumed = (tmp_path / "csv" / "version_1" / "metrics.csv").read_text().splitlines()
    steps = {int(line.split(",")[header_index(resumed[0], "step")]) for line in resumed[1:]}
    assert min(steps) >= 2


def header_index(header: str, name: str) -> int:
    return header.split(",").index(name)


@pytest.mark.slow
def test_ddp_cpu_smoke_run(tmp_path, run_cli, tiny_train_overrides):
    proc = run_cli(
        "safemap_geo.cli.train",
        *tiny_train_overrides,
        "trainer=ddp_cpu",
        "trainer.max_steps=2",
        "trainer.val_check_interval=2",
        f"hydra.run.dir={tmp_path}",
        timeout=400,
    )
    log = proc.stdout + proc.stderr
    assert "MEMBER: 2/2" in log
    ckpt = torch.load(tmp_path / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)
    assert ckpt["global_step"] == 2
    assert "val/mAP" in (tmp_path / "csv" / "version_0" / "metrics.csv").read_text()


@pytest.mark.slow
def test_ablation_sweep_evaluates_each_run_and_gathers(tmp_path, run_cli, tiny_train_overrides, monkeypatch):
    import shutil

    conf = tmp_path / "conf"
    shutil.copytree(CONF, conf)
    (conf / "ablation").mkdir(exist_ok=True)
    for name, layers in (("one_layer", 1), ("two_layers", 2)):
        (conf / "ablation" / f"{name}.yaml").write_text(
            f"# @package _global_\nmodel:\n  num_layers: {layers}\n"
        )
    monkeypatch.setenv("SAFEMAP_CONFIG_DIR", str(conf))
    sweep = tmp_path / "sweep"
    run_cli(
        "safemap_geo.cli.train",
        "-m",
        *tiny_train_overrides,
        "trainer.max_steps=1",
        "trainer.val_check_interval=1",
        "eval_after.enabled=true",
        "eval_after.conditions=[full,missing:CAM_FRONT]",
        "eval_after.num_vis=1",
        "model_name=abl",
        "seed=3",
        "ablation=one_layer,two_layers",
        f"hydra.sweep.dir={sweep}",
    )
    for job in ("0", "1"):
        rows = json.loads((sweep / job / "report.json").read_text())["results"]
        assert [r["condition"] for r in rows] == ["full", "missing:CAM_FRONT"]
        assert {(r["seed"], r["data_seed"]) for r in rows} == {(3, 42)}  # trained on seed 3, scored on 42
    proc = run_cli("safemap_geo.cli.report", str(sweep))
    assert "abl [ablation=one_layer]" in proc.stdout and "abl [ablation=two_layers]" in proc.stdout


@pytest.mark.slow
def test_resume_refuses_a_differently_configured_network(
    trained_run, tmp_path, run_cli, tiny_train_overrides
):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(trained_run, run)
    proc = run_cli(
        "safemap_geo.cli.train",
        *tiny_train_overrides,
        "model.num_vec=12",
        "trainer.max_steps=4",
        "ckpt_path=last",
        f"hydra.run.dir={run}",
        check=False,
    )
    assert proc.returncode != 0
    assert "different model config (model.num_vec)" in proc.stderr


@pytest.mark.slow
def test_resume_accepts_a_checkpoint_saved_before_an_option_existed(
    trained_run, tmp_path, run_cli, tiny_train_overrides
):
    """A run saved by code without an option (here ``depth_bins``, removed from its saved config) resumes when
    the option is at its default, and is refused at another value."""
    import shutil

    import torch

    run = tmp_path / "run"
    shutil.copytree(trained_run, run)
    last = run / "checkpoints" / "last.ckpt"
    ckpt = torch.load(last, map_location="cpu", weights_only=False)
    del ckpt["run_config"]["model"]["depth_bins"]
    torch.save(ckpt, last)
    common = (*tiny_train_overrides, "trainer.max_steps=3", "ckpt_path=last", f"hydra.run.dir={run}")
    proc = run_cli("safemap_geo.cli.train", *common, "model.depth_bins=8", check=False)
    assert proc.returncode != 0 and "different model config (model.depth_bins)" in proc.stderr
    run_cli("safemap_geo.cli.train", *common)
    assert torch.load(last, map_location="cpu", weights_only=False)["global_step"] == 3


def test_robust_arms_differ_only_in_the_safemap_modules():
    """The robust fine-tune comparison is fair: maskaug and SafeMap share data, schedule, steps, masking and
    start."""
    mask = OmegaConf.to_container(_compose("train", ["experiment=robust_maskaug", "seed=1"]), resolve=False)
    safe = OmegaConf.to_container(_compose("train", ["experiment=robust_safemap", "seed=1"]), resolve=False)
    for key in ("data", "trainer", "optimizer", "scheduler", "module", "criterion", "grid", "seed"):
        assert mask[key] == safe[key], key
    assert (
        mask["model"]["init_from"]
        == safe["model"]["init_from"]
        == "runs/reference/baseline/checkpoints/last.ckpt"
    )
    assert mask["module"]["view_masking"]["prob"] > 0
    assert not mask["model"]["gpvr"]["enabled"] and not mask["model"]["dbevc"]["enabled"]
    assert safe["model"]["gpvr"]["enabled"] and safe["model"]["dbevc"]["enabled"]
    other = {
        k for k in set(mask["model"]) | set(safe["model"]) if mask["model"].get(k) != safe["model"].get(k)
    }
    assert other == {"gpvr", "dbevc"}
    assert safe["hydra"]["run"]["dir"] == "runs/robust/${model_name}-s${seed}"


def test_long_robust_arms_differ_only_in_the_safemap_modules():
    """protocol=finetune_long: 3x the steps of the default protocol, and still a fair pair with the tuned
    SafeMap arm (the G-PVR learning-rate group acts on G-PVR's parameters only, which the control does not
    have)."""
    long = ["protocol=finetune_long", "seed=1"]
    mask = OmegaConf.to_container(_compose("train", ["experiment=robust_maskaug", *long]), resolve=False)
    safe = OmegaConf.to_container(
        _compose("train", ["experiment=robust_safemap_tuned", *long]), resolve=False
    )
    short = OmegaConf.to_container(_compose("train", ["experiment=robust_maskaug", "seed=1"]), resolve=False)
    assert mask["trainer"]["max_steps"] == 3 * short["trainer"]["max_steps"] == 3600
    for key in ("data", "trainer", "optimizer", "scheduler", "criterion", "grid", "seed"):
        assert mask[key] == safe[key], key
    assert {k for k in mask["module"] if mask["module"][k] != safe["module"][k]} == {"lr_mults"}
    assert safe["module"]["lr_mults"] == {"gpvr": 10.0}
    other = {
        k for k in set(mask["model"]) | set(safe["model"]) if mask["model"].get(k) != safe["model"].get(k)
    }
    assert other == {"gpvr", "dbevc"}
    assert safe["model"]["gpvr"]["enabled"] and safe["model"]["gpvr"]["rec_weight"] == 5.0
