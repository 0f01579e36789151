"""Build a run from a composed Hydra config: data module, LightningModule, callbacks, loggers, trainer.

Kept apart from the CLI so tests and notebooks build exactly what ``safemap-train`` builds.
"""

from __future__ import annotations

import dataclasses
import importlib.util
from collections.abc import Mapping
from typing import Any

import lightning.pytorch as pl
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from torch import nn

from safemap_geo.geometry import check_image_size
from safemap_geo.lit.checkpoint import load_baseline_weights
from safemap_geo.lit.module import MapLitModule
from safemap_geo.utils.defaults import signature_defaults

__all__ = [
    "MODEL_BUILD_KEYS",
    "build_callbacks",
    "build_datamodule",
    "build_lit_module",
    "build_loggers",
    "build_trainer",
    "check_config",
    "run_config",
    "tensorboard_logger",
]


def tensorboard_logger(save_dir: str, name: str = "tensorboard", **kwargs: Any) -> pl.loggers.Logger | None:
    """A ``TensorBoardLogger`` when ``tensorboard`` (or ``tensorboardX``) is installed, else None
    (skipped)."""
    if importlib.util.find_spec("tensorboard") is None and importlib.util.find_spec("tensorboardX") is None:
        return None
    from lightning.pytorch.loggers import TensorBoardLogger

    return TensorBoardLogger(save_dir=save_dir, name=name, **kwargs)


def _positive_int(cfg: DictConfig, key: str, allow_zero: bool = False) -> None:
    value = OmegaConf.select(cfg, key)
    if value is None:
        return
    if isinstance(value, bool) or not isinstance(value, int) or value < (0 if allow_zero else 1):
        raise ValueError(
            f"{key} must be a {'non-negative' if allow_zero else 'positive'} integer, got {value!r}"
        )


def check_config(cfg: DictConfig) -> None:
    """Validate the numbers a run depends on before anything heavy is built (ValueError naming the key)."""
    for key in ("data.batch_size", "data.train_size", "data.val_size"):
        _positive_int(cfg, key)
    _positive_int(cfg, "data.num_workers", allow_zero=True)
    _positive_int(cfg, "data.test_size", allow_zero=True)
    check_image_size(OmegaConf.select(cfg, "data.image_size"), "data.image_size")
    seed = OmegaConf.select(cfg, "seed")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    lr = OmegaConf.select(cfg, "optimizer.lr")
    if lr is not None and not float(lr) > 0:
        raise ValueError(f"optimizer.lr must be positive, got {lr}")
    _check_training_values(cfg)


def _number(cfg: DictConfig, key: str, low: float | None = None, high: float | None = None) -> None:
    value = OmegaConf.select(cfg, key)
    if value is None:
        return
    if isinstance(value, bool) or not isinstance(value, int | float) or value != value:
        raise ValueError(f"{key} must be a number, got {value!r}")
    if (low is not None and value < low) or (high is not None and value > high):
        bounds = f"[{low if low is not None else '-inf'}, {high if high is not None else 'inf'}]"
        raise ValueError(f"{key} must lie in {bounds}, got {value!r}")


def _check_training_values(cfg: DictConfig) -> None:
    """Values of features that may be switched off are checked too: a later switch-on must not fail late."""
    from safemap_geo.lit.view_masking import ViewMasking

    rig_cfg = OmegaConf.select(cfg, "rig")
    names = list(instantiate(rig_cfg).names) if rig_cfg is not None and "_target_" in rig_cfg else None
    vm = OmegaConf.select(cfg, "module.view_masking")
    if vm is not None:
        vm = OmegaConf.to_container(vm, resolve=True)
        known = [f.name for f in dataclasses.fields(ViewMasking)]
        unknown = set(vm) - set(known)
        if unknown:
            raise ValueError(
                f"module.view_masking: unknown keys {sorted(unknown)}; known: {', '.join(known)}"
            )
        masking = ViewMasking(**vm)
        if names is not None:
            num_views = len(names)
            if masking.k >= num_views:
                raise ValueError(
                    f"module.view_masking.k={masking.k} leaves no view of the rig's {num_views} "
                    f"cameras; use k < {num_views} (checked also while view_masking.prob=0)"
                )
    mode = OmegaConf.select(cfg, "module.nonfinite_loss")
    if mode is not None and mode not in ("error", "skip"):
        raise ValueError(f"module.nonfinite_loss must be 'error' or 'skip', got {mode!r}")
    steps = OmegaConf.select(cfg, "trainer.max_steps")
    if steps is not None and (
        isinstance(steps, bool) or not isinstance(steps, int) or steps == 0 or steps < -1
    ):
        raise ValueError(f"trainer.max_steps must be a positive integer (or -1: no limit), got {steps!r}")
    vci = OmegaConf.select(cfg, "trainer.val_check_interval")
    if isinstance(vci, int) and not isinstance(vci, bool):
        _positive_int(cfg, "trainer.val_check_interval")
    else:
        _number(cfg, "trainer.val_check_interval", 0.0, 1.0)
    _number(cfg, "trainer.gradient_clip_val", 0.0)
    _positive_int(cfg, "callbacks.model_checkpoint.every_n_train_steps", allow_zero=True)
    _positive_int(cfg, "scheduler.warmup_steps", allow_zero=True)
    for key in ("scheduler.warmup_ratio", "scheduler.min_lr_ratio"):
        _number(cfg, key, 0.0, 1.0)
    _number(cfg, "optimizer.weight_decay", 0.0)
    _number(cfg, "paths.min_free_mb", 0.0)
    ea = OmegaConf.select(cfg, "eval_after")
    if ea is not None:  # checked now, not after hours of training
        if ea.get("checkpoint", "best") not in ("best", "last"):
            raise ValueError(f"eval_after.checkpoint must be 'best' or 'last', got {ea.get('checkpoint')!r}")
        if ea.get("split", "test") not in ("val", "test"):
            raise ValueError(f"eval_after.split must be 'val' or 'test', got {ea.get('split')!r}")
        if names is not None and ea.get("conditions") is not None:
            from safemap_geo.lit.conditions import expand_conditions

            try:
                expand_conditions(list(ea.conditions), names)
            except ValueError as e:
                raise ValueError(f"eval_after.conditions: {e}") from None


def run_config(cfg: DictConfig) -> dict[str, Any]:
    """The resolved config as plain containers, without Hydra's own node (what checkpoints store)."""
    container = OmegaConf.to_container(cfg, resolve=True, throw_on_missing=False)
    assert isinstance(container, dict)
    container.pop("hydra", None)
    return container


def build_datamodule(cfg: DictConfig | Mapping[str, Any]) -> pl.LightningDataModule:
    """Instantiate ``cfg.data``."""
    return instantiate(cfg["data"])


#: keys of the model config that :func:`build_model` reads itself (no arguments of the model's ``_target_``)
MODEL_BUILD_KEYS = ("init_from",)


def build_model(cfg: DictConfig) -> nn.Module:
    """The network of ``cfg.model``; with ``model.init_from`` (a fine-tune) its weights start from that
    baseline checkpoint (:func:`~safemap_geo.lit.checkpoint.load_baseline_weights`)."""
    model_cfg = OmegaConf.to_container(cfg.model, resolve=True)
    assert isinstance(model_cfg, dict)
    build = {key: model_cfg.pop(key, None) for key in MODEL_BUILD_KEYS}
    init_from = build["init_from"]
    model = instantiate(model_cfg)
    if init_from is not None and str(init_from).strip() not in ("", "null", "None"):
        load_baseline_weights(model, init_from)
    return model


def _module_options() -> set[str]:
    """The ``module`` config keys: :class:`MapLitModule`'s options, less what the builder passes itself."""
    return set(signature_defaults(MapLitModule)) - {"run_config"}


def build_lit_module(cfg: DictConfig, save_config: bool = True) -> MapLitModule:
    """Model, criterion, optimiser and scheduler partials from ``cfg`` wrapped in a :class:`MapLitModule`."""
    grid = instantiate(cfg.grid)
    model = build_model(cfg)
    criterion = instantiate(cfg.criterion)
    optimizer = instantiate(cfg.optimizer)
    scheduler = instantiate(cfg.scheduler) if cfg.get("scheduler") is not None else None
    module_cfg = OmegaConf.to_container(cfg.get("module", {}), resolve=True)
    assert isinstance(module_cfg, dict)
    known = _module_options()
    unknown = set(module_cfg) - known
    if unknown:
        raise ValueError(f"module: unknown keys {sorted(unknown)}; known: {sorted(known)}")
    return MapLitModule(
        model=model,
        criterion=criterion,
        optimizer=optimizer,
        scheduler=scheduler,
        grid=grid,
        run_config=run_config(cfg) if save_config else None,
        **module_cfg,
    )


def _instantiate_group(group: Any, kind: str) -> list[Any]:
    out = []
    if group is None:
        return out
    if not isinstance(group, Mapping | DictConfig):
        raise ValueError(f"{kind} must be a mapping of name -> config, got {type(group).__name__}")
    for name, conf in group.items():
        if conf is None:
            continue
        if not isinstance(conf, Mapping | DictConfig) or "_target_" not in conf:
            raise ValueError(f"{kind}.{name} needs a _target_")
        obj = instantiate(conf)
        if obj is not None:
            out.append(obj)
    return out


def build_callbacks(cfg: DictConfig) -> list[pl.Callback]:
    """Instantiate every entry of ``cfg.callbacks`` (a null entry disables one)."""
    return _instantiate_group(cfg.get("callbacks"), "callbacks")


def build_loggers(cfg: DictConfig) -> list[pl.loggers.Logger]:
    """Instantiate every entry of ``cfg.logger``; factories returning None (TensorBoard missing) are
    skipped."""
    return _instantiate_group(cfg.get("logger"), "logger")


def build_trainer(
    cfg: DictConfig,
    callbacks: list[pl.Callback] | None = None,
    loggers: list[pl.loggers.Logger] | None = None,
) -> pl.Trainer:
    """Instantiate ``cfg.trainer`` with the callbacks and loggers (no loggers: logging off).

    Progress-bar callbacks are dropped when ``trainer.enable_progress_bar`` is false; with
    ``trainer.enable_model_summary`` (Lightning's default) the summary is :class:`ParameterSummary`
    unless a model-summary callback is given.
    """
    from lightning.pytorch.callbacks import ModelSummary, ProgressBar

    from safemap_geo.lit.summary import ParameterSummary

    callbacks = list(callbacks or [])
    if not cfg.trainer.get("enable_progress_bar", True):
        callbacks = [c for c in callbacks if not isinstance(c, ProgressBar)]
    summaries = [c for c in callbacks if isinstance(c, ModelSummary)]
    if not cfg.trainer.get("enable_model_summary", True):
        callbacks = [c for c in callbacks if not isinstance(c, ModelSummary)]
    elif not summaries:
        callbacks.append(ParameterSummary())
    return instantiate(cfg.trainer, callbacks=callbacks, logger=loggers if loggers else False)
