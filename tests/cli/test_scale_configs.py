"""GPU, DDP and SLURM trainer configs, the submitit launcher and the Optuna sweeper: compose and run."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.utils import instantiate
from omegaconf import OmegaConf

from safemap_geo.utils.paths import config_dir


def _compose(overrides):
    GlobalHydra.instance().clear()
    with initialize_config_dir(str(config_dir()), version_base="1.3"):
        return compose("train", overrides=list(overrides), return_hydra_config=True)


def test_gpu_trainer_is_bf16_mixed_and_builds_here():
    cfg = _compose(["trainer=gpu"])
    assert cfg.trainer.accelerator == "auto" and cfg.trainer.precision == "bf16-mixed"
    trainer = instantiate(cfg.trainer, default_root_dir=None, logger=False, enable_checkpointing=False)
    assert trainer.precision == "bf16-mixed"  # on this CPU machine `auto` is the CPU


def test_ddp_trainer_reads_the_node_count(monkeypatch):
    monkeypatch.setenv("NUM_NODES", "3")
    cfg = _compose(["trainer=ddp"])
    assert cfg.trainer.strategy == "ddp" and cfg.trainer.devices == "auto" and cfg.trainer.sync_batchnorm
    assert cfg.trainer.num_nodes == 3 and cfg.trainer.precision == "bf16-mixed"


def test_ddp_slurm_trainer_reads_slurm_variables(monkeypatch):
    monkeypatch.setenv("SLURM_NNODES", "2")
    monkeypatch.setenv("SLURM_NTASKS_PER_NODE", "4")
    cfg = _compose(["trainer=ddp_slurm"])
    assert cfg.trainer.num_nodes == 2 and cfg.trainer.devices == 4
    env = instantiate(cfg.trainer.plugins[0])
    assert type(env).__name__ == "SLURMEnvironment" and env.auto_requeue is False


@pytest.mark.parametrize("launcher", ["submitit_slurm", "slurm"])
def test_submitit_launchers_compose(launcher):
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher", reason="the [cluster] extra")
    cfg = _compose([f"hydra/launcher={launcher}", "trainer=ddp_slurm"])
    assert cfg.hydra.launcher._target_.endswith("SlurmLauncher")
    if launcher == "slurm":
        assert (
            cfg.hydra.launcher.nodes == 2
            and cfg.hydra.launcher.tasks_per_node == cfg.hydra.launcher.gpus_per_node
        )
        assert cfg.hydra.launcher.max_num_timeout > 0


def test_optuna_search_composes():
    pytest.importorskip("hydra_plugins.hydra_optuna_sweeper", reason="the [cluster] extra")
    cfg = _compose(["hparams_search=optuna_lr_wd"])
    assert cfg.hydra.sweeper._target_.endswith("OptunaSweeper") and cfg.hydra.sweeper.direction == "maximize"
    assert "optimizer.lr" in cfg.hydra.sweeper.params


@pytest.mark.parametrize("group", ["trainer=ddp", "hydra/launcher=slurm"])
def test_cfg_job_prints_the_composed_config(run_cli, group):
    proc = run_cli("safemap_geo.cli.train", group, "--cfg", "job")
    job = yaml.safe_load(proc.stdout)
    assert job["trainer"]["_target_"] == "lightning.pytorch.Trainer" and "logger" in job


@pytest.mark.slow
def test_optuna_sweep_runs_two_tiny_trials(run_cli, tiny_train_overrides, tmp_path):
    pytest.importorskip("hydra_plugins.hydra_optuna_sweeper", reason="the [cluster] extra")
    sweep = tmp_path / "sweep"
    run_cli(
        "safemap_geo.cli.train",
        "-m",
        "hparams_search=optuna_lr_wd",
        "hydra.sweeper.n_trials=2",
        *tiny_train_overrides,
        "trainer.max_steps=1",
        "trainer.val_check_interval=1",
        "logger=csv",
        f"hydra.sweep.dir={sweep}",
        timeout=600,
    )
    result = yaml.safe_load((sweep / "optimization_results.yaml").read_text())
    assert result["name"] == "optuna" and set(result["best_params"]) == {
        "optimizer.lr",
        "optimizer.weight_decay",
    }
    assert 0.0 <= float(result["best_value"]) <= 1.0
    runs = sorted(p.name for p in Path(sweep).iterdir() if p.is_dir() and p.name.isdigit())
    assert runs == ["0", "1"]
    lrs = {OmegaConf.load(sweep / r / ".hydra" / "config.yaml").optimizer.lr for r in runs}
    assert len(lrs) == 2  # two different trials
