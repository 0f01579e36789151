"""Checkpoints that mean what they say: a true last.ckpt, and a killed-and-resumed run equal to an uninterrupted one.

The runs are tiny (conftest's overrides: 8 training samples, batch 2, so 4 batches an epoch). In-process runs
use one torch thread, like the subprocess runs (OMP_NUM_THREADS=1), so every run computes the same floats.
"""

import signal
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra

from safemap_geo.cli.train import train
from safemap_geo.utils.paths import config_dir

HERE = str(Path(__file__).parent)
# 9 steps over 3 epochs; validation at 4 and 8; last.ckpt every 2 steps; kill at step 7 (mid-epoch 1, after the
# save at step 6)
RESUME = ("trainer.max_steps=9", "trainer.val_check_interval=4", "callbacks.model_checkpoint.every_n_train_steps=2",
          "module.view_masking.prob=0.5", "logger=csv")
SAFEMAP = ("model=safemap", "model.gpvr.num_heads=2", "model.gpvr.num_points=4", "model.gpvr.resample=true",
           "model.gpvr.dropout=0.1")


@pytest.fixture
def one_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def _train_in_process(run_dir: Path, overrides) -> dict:
    GlobalHydra.instance().clear()
    with initialize_config_dir(str(config_dir()), version_base="1.3"):
        cfg = compose("train", overrides=[*overrides, f"paths.output_dir={run_dir}"])
    return train(cfg)


def _weights(run_dir: Path) -> dict[str, torch.Tensor]:
    ckpt = torch.load(run_dir / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)
    return ckpt["state_dict"]


def _max_abs_diff(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> float:
    assert a.keys() == b.keys()
    return max(float((a[k].double() - b[k].double()).abs().max()) if a[k].numel() else 0.0 for k in a)


def test_last_checkpoint_is_the_final_step_when_val_never_improves(tmp_path, one_thread, tiny_train_overrides):
    result = _train_in_process(tmp_path, [*tiny_train_overrides, "trainer.max_steps=10", "trainer.val_check_interval=3"])
    assert result["metrics"]["val/mAP"] == 0.0  # never improves after the first validation
    last = torch.load(tmp_path / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)
    best = torch.load(tmp_path / "checkpoints" / "best.ckpt", map_location="cpu", weights_only=False)
    assert last["global_step"] == 10
    assert best["global_step"] == 3


@pytest.mark.slow
@pytest.mark.parametrize("model", ["baseline", "safemap"])
def test_killed_and_resumed_run_equals_the_uninterrupted_one(model, tmp_path, one_thread, run_cli,
                                                             tiny_train_overrides):
    run = [*tiny_train_overrides, *RESUME, *(SAFEMAP if model == "safemap" else ())]
    _train_in_process(tmp_path / "a", run)
    _train_in_process(tmp_path / "b", run)
    straight = _weights(tmp_path / "a")
    assert _max_abs_diff(straight, _weights(tmp_path / "b")) == 0.0  # the comparison means something

    killed = tmp_path / "killed"
    proc = run_cli("safemap_geo.cli.train", *run, f"hydra.run.dir={killed}",
                   "+callbacks.kill._target_=crash_callback.KillAfterStep", "+callbacks.kill.step=7",
                   extra_pythonpath=HERE, check=False)
    assert proc.returncode == -signal.SIGKILL, proc.stderr[-3000:]
    ckpt = torch.load(killed / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)
    assert ckpt["global_step"] == 6
    loader = ckpt["loops"]["fit_loop"]["state_dict"]["combined_loader"][0]
    assert (loader["epoch"], loader["batches"]) == (1, 2)  # mid-epoch: 2 of the 4 batches of epoch 1

    result = _train_in_process(killed, [*run, "ckpt_path=last"])
    assert result["global_step"] == 9
    assert _max_abs_diff(straight, _weights(killed)) == 0.0
