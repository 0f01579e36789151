"""Checkpoints that mean what they say: a true last.ckpt, and interrupted-and-resumed runs equal to
uninterrupted ones.

The runs are tiny (conftest's overrides: 8 training samples, batch 2, so 4 batches an epoch). In-process runs
use one torch thread, like the subprocess runs (OMP_NUM_THREADS=1), so every run computes the same floats.
"""

import os
import re
import signal
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra

from safemap_geo.lit.training import EXIT_SIGTERM, train
from safemap_geo.utils.io import DirectoryLock
from safemap_geo.utils.paths import config_dir

HERE = str(Path(__file__).parent)
# 9 steps over 3 epochs; validation at 4 and 8; last.ckpt every 2 steps
RESUME = (
    "trainer.max_steps=9",
    "trainer.val_check_interval=4",
    "callbacks.model_checkpoint.every_n_train_steps=2",
    "module.view_masking.prob=0.5",
    "logger=csv",
)
# SafeMap with every random stream on: view masking, G-PVR reference-point redraws and dropout
SAFEMAP = (
    "model=safemap",
    "model.gpvr.num_heads=2",
    "model.gpvr.num_points=4",
    "model.gpvr.resample=true",
    "model.gpvr.dropout=0.1",
)


@pytest.fixture(scope="module")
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


def _ckpt(run_dir: Path, name: str = "last.ckpt") -> dict:
    return torch.load(run_dir / "checkpoints" / name, map_location="cpu", weights_only=False)


def _max_abs_diff(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> float:
    assert a.keys() == b.keys()
    return max(float((a[k].double() - b[k].double()).abs().max()) if a[k].numel() else 0.0 for k in a)


def _run(model: str, tiny: tuple[str, ...]) -> list[str]:
    return [*tiny, *RESUME, *(SAFEMAP if model == "safemap" else ())]


@pytest.fixture(scope="module")
def straight(tmp_path_factory, one_thread, tiny_train_overrides):
    """Per model: the final weights of an uninterrupted run, checked equal to a second uninterrupted run."""
    cache: dict[str, dict[str, torch.Tensor]] = {}

    def get(model: str) -> dict[str, torch.Tensor]:
        if model not in cache:
            root = tmp_path_factory.mktemp(f"straight_{model}")
            _train_in_process(root / "a", _run(model, tiny_train_overrides))
            _train_in_process(root / "b", _run(model, tiny_train_overrides))
            a, b = _ckpt(root / "a")["state_dict"], _ckpt(root / "b")["state_dict"]
            assert (
                _max_abs_diff(a, b) == 0.0
            )  # two uninterrupted runs agree bitwise: the comparison means something
            cache[model] = a
        return cache[model]

    return get


def test_last_checkpoint_is_the_final_step_when_val_never_improves(
    tmp_path, one_thread, tiny_train_overrides
):
    result = _train_in_process(
        tmp_path, [*tiny_train_overrides, "trainer.max_steps=10", "trainer.val_check_interval=3"]
    )
    assert result["metrics"]["val/mAP"] == 0.0  # never improves after the first validation
    assert _ckpt(tmp_path)["global_step"] == 10
    assert _ckpt(tmp_path, "best.ckpt")["global_step"] == 3


@pytest.mark.slow
@pytest.mark.parametrize("model", ["baseline", "safemap"])
def test_sigkilled_and_resumed_run_equals_the_uninterrupted_one(
    model, straight, tmp_path, run_cli, tiny_train_overrides
):
    run = _run(model, tiny_train_overrides)
    proc = run_cli(
        "safemap_geo.cli.train",
        *run,
        f"hydra.run.dir={tmp_path}",
        "+callbacks.kill._target_=crash_callback.KillAfterStep",
        "+callbacks.kill.step=7",
        extra_pythonpath=HERE,
        check=False,
    )
    assert proc.returncode == -signal.SIGKILL, proc.stderr[-3000:]
    ckpt = _ckpt(tmp_path)
    assert ckpt["global_step"] == 6  # the save point before the kill
    loader = ckpt["loops"]["fit_loop"]["state_dict"]["combined_loader"][0]
    assert (loader["epoch"], loader["batches"]) == (1, 2)  # mid-epoch: 2 of the 4 batches of epoch 1

    result = _train_in_process(tmp_path, [*run, "ckpt_path=last"])
    assert result["global_step"] == 9
    assert _max_abs_diff(straight(model), _ckpt(tmp_path)["state_dict"]) == 0.0


@pytest.mark.slow
def test_sigterm_writes_last_exits_143_and_the_same_command_resumes(
    straight, tmp_path, run_cli, tiny_train_overrides
):
    run = [*_run("baseline", tiny_train_overrides), "ckpt_path=last"]
    proc = run_cli(
        "safemap_geo.cli.train",
        *run,
        f"hydra.run.dir={tmp_path}",
        "+callbacks.term._target_=crash_callback.SigtermAtStep",
        "+callbacks.term.step=5",
        extra_pythonpath=HERE,
        check=False,
    )
    assert proc.returncode == EXIT_SIGTERM, proc.stderr[-3000:]
    assert "run the same command with ckpt_path=last" in proc.stdout + proc.stderr
    assert _ckpt(tmp_path)["global_step"] == 5  # written at SIGTERM, between the every-2-steps save points
    assert not list((tmp_path / "checkpoints").glob("*.tmp"))

    result = _train_in_process(tmp_path, run)  # the same command again
    assert result["global_step"] == 9
    assert _max_abs_diff(straight("baseline"), _ckpt(tmp_path)["state_dict"]) == 0.0


@pytest.mark.slow
def test_nonfinite_loss_stops_naming_step_and_terms_and_keeps_finite_checkpoints(
    tmp_path, run_cli, tiny_train_overrides
):
    """Each run in a fresh process (the NaN comes from tests/cli/crash_callback.py at step 3)."""
    nan = ["+callbacks.nan._target_=crash_callback.NanLossAtStep", "+callbacks.nan.step=3"]
    run = [*tiny_train_overrides, *RESUME, *nan]
    proc = run_cli(
        "safemap_geo.cli.train",
        *run,
        f"hydra.run.dir={tmp_path / 'error'}",
        extra_pythonpath=HERE,
        check=False,
    )
    assert proc.returncode != 0
    assert re.search(
        r"FloatingPointError: non-finite training loss at global step 3 .*loss_pts.* not finite; "
        r"terms: .*loss_pts=nan",
        proc.stderr,
    ), proc.stderr[-3000:]
    last = _ckpt(tmp_path / "error")
    assert last["global_step"] == 2
    assert all(bool(torch.isfinite(v).all()) for v in last["state_dict"].values() if v.is_floating_point())

    run_cli(
        "safemap_geo.cli.train",
        *run,
        "module.nonfinite_loss=skip",
        f"hydra.run.dir={tmp_path / 'skip'}",
        extra_pythonpath=HERE,
    )
    last = _ckpt(tmp_path / "skip")
    assert last["global_step"] == 9
    assert last["nonfinite_skipped"] == 1
    assert all(bool(torch.isfinite(v).all()) for v in last["state_dict"].values() if v.is_floating_point())


def test_second_training_in_the_same_run_directory_refuses(tmp_path, tiny_train_overrides):
    with DirectoryLock(tmp_path, name=".train.lock"):
        with pytest.raises(
            ValueError, match=rf"run directory {tmp_path} is in use by another process \(pid {os.getpid()}\)"
        ):
            _train_in_process(tmp_path, [*tiny_train_overrides, "trainer.max_steps=1"])
    assert not (tmp_path / "checkpoints").exists()


def test_unwritable_or_full_run_directory_is_refused_before_training(tmp_path, tiny_train_overrides):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    with pytest.raises(ValueError, match="run directory .*file/run is not writable"):
        _train_in_process(blocker / "run", [*tiny_train_overrides, "trainer.max_steps=1"])
    with pytest.raises(ValueError, match=r"MiB free, need at least"):
        _train_in_process(
            tmp_path / "full", [*tiny_train_overrides, "trainer.max_steps=1", "paths.min_free_mb=1e12"]
        )
    assert not (tmp_path / "full" / "checkpoints").exists()


@pytest.mark.parametrize(
    "module,args,message",
    [
        (
            "train",
            ("module.view_masking.k=9",),
            "error: module.view_masking.k=9 leaves no view of the rig's 6 cameras",
        ),
        ("train", ("trainer.max_steps=0",), "error: trainer.max_steps must be a positive integer"),
        (
            "evaluate",
            ("ckpt_path=/nonexistent/x.ckpt",),
            "error: ckpt_path=/nonexistent/x.ckpt: no such checkpoint file",
        ),
        ("gen", ("num_samples=0",), "error: num_samples must be >= 1"),
    ],
)
def test_cli_user_error_is_one_line_and_exit_2(module, args, message, tmp_path, monkeypatch, capsys):
    import importlib

    monkeypatch.delenv("HYDRA_FULL_ERROR", raising=False)
    monkeypatch.setattr(sys, "argv", [module, *args, f"hydra.run.dir={tmp_path}"])
    with pytest.raises(SystemExit) as exit_info:
        importlib.import_module(f"safemap_geo.cli.{module}").main()
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert err.strip().splitlines()[-1].startswith(message), err[-2000:]
    assert "Traceback" not in err

    monkeypatch.setenv("HYDRA_FULL_ERROR", "1")  # the traceback on demand
    with pytest.raises(ValueError):
        importlib.import_module(f"safemap_geo.cli.{module}").main()
