import importlib.util

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from lightning.pytorch.callbacks import ProgressBar
from omegaconf import OmegaConf

from safemap_geo.lit.builders import (
    build_callbacks,
    build_loggers,
    build_trainer,
    run_config,
    tensorboard_logger,
)
from safemap_geo.lit.checkpoint import AtomicModelCheckpoint
from safemap_geo.lit.tracking import ResumableProgressBar
from safemap_geo.utils.paths import config_dir


def _cfg(overrides=()):
    GlobalHydra.instance().clear()
    with initialize_config_dir(str(config_dir()), version_base="1.3"):
        cfg = compose("train", overrides=list(overrides))
    cfg.paths.output_dir = "/tmp/safemap-builders-test"  # outside a Hydra run the runtime dir is unknown
    return cfg


def test_tensorboard_only_when_installed(tmp_path):
    installed = importlib.util.find_spec("tensorboard") or importlib.util.find_spec("tensorboardX")
    assert (tensorboard_logger(str(tmp_path)) is None) == (not installed)


def test_callbacks_loggers_trainer():
    cfg = _cfg(["trainer.enable_progress_bar=false"])
    callbacks = build_callbacks(cfg)
    assert any(isinstance(c, AtomicModelCheckpoint) for c in callbacks)
    assert any(isinstance(c, ResumableProgressBar) for c in callbacks)  # dropped by the trainer below
    loggers = build_loggers(cfg)
    assert [type(lg).__name__ for lg in loggers][0] == "CSVLogger"
    trainer = build_trainer(cfg, callbacks, loggers)
    assert not any(isinstance(c, ProgressBar) for c in trainer.callbacks)
    assert trainer.gradient_clip_val == 35.0 and trainer.max_steps == cfg.trainer.max_steps


def test_bad_callback_entry():
    cfg = _cfg(["+callbacks.broken.dirpath=x"])
    with pytest.raises(ValueError, match="callbacks.broken needs a _target_"):
        build_callbacks(cfg)


def test_run_config_is_plain_and_hydra_free():
    cfg = _cfg()
    out = run_config(cfg)
    assert isinstance(out, dict) and "hydra" not in out
    assert out["model"]["rig"]["image_size"] == list(cfg.data.image_size)
    assert OmegaConf.create(out).model._target_ == "safemap_geo.models.MapTRLite"
