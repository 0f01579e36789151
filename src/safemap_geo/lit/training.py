"""The training engine of ``safemap-train``: check the config, lock the run directory, resume, fit, and
score the result when ``eval_after.enabled``.

Before training every config value is checked, the run directory must be writable with ``paths.min_free_mb``
free, and it is locked (a second training started in the same directory refuses). SIGTERM (SLURM,
Kubernetes) ends the current batch, writes ``last.ckpt`` and exits with status 143; re-running the same
command with ``ckpt_path=last`` resumes exactly (docs/reliability.md). Every start appends the machine setting
it computes on (CPU instruction level, torch threads, versions) to ``<run dir>/environment.json`` and warns
when a resume's differs.
"""

from __future__ import annotations

import os
from typing import Any

from lightning.pytorch.utilities.exceptions import SIGTERMException
from omegaconf import DictConfig, OmegaConf

from safemap_geo.lit.builders import (
    build_callbacks,
    build_datamodule,
    build_lit_module,
    build_loggers,
    build_trainer,
    check_config,
    run_config,
)
from safemap_geo.lit.checkpoint import load_checkpoint, resolve_ckpt_path
from safemap_geo.lit.config_defaults import config_differences
from safemap_geo.lit.trusted import vet_resume_state
from safemap_geo.utils.io import DirectoryLock, check_writable_dir
from safemap_geo.utils.logging import get_logger
from safemap_geo.utils.paths import config_dir
from safemap_geo.utils.seeding import seed_all

__all__ = ["EXIT_SIGTERM", "check_resume_compatible", "evaluate_after_training", "train"]

log = get_logger(__name__)

# the shell's status of a process ended by SIGTERM (128 + 15): schedulers read it as "interrupted"
EXIT_SIGTERM = 143


def _is_launcher_process() -> bool:
    """False in the extra processes Lightning's DDP launcher starts (they re-run this command)."""
    return os.environ.get("LOCAL_RANK", "0") == "0" and os.environ.get("NODE_RANK", "0") == "0"


def train(cfg: DictConfig) -> dict[str, Any]:
    """Fit the model of ``cfg``; returns
    ``{"metrics": {...}, "best_model_path", "last_model_path", "global_step"}``."""
    check_config(cfg)
    output_dir = cfg.paths.output_dir
    lock = None
    if _is_launcher_process():
        check_writable_dir(
            output_dir, int(float(cfg.paths.get("min_free_mb", 0)) * 2**20), what="run directory"
        )
        lock = DirectoryLock(output_dir, name=".train.lock", what="run directory").acquire()
    try:
        return _train(cfg, output_dir)
    finally:
        if lock is not None:
            lock.release()


def _resume_point(cfg: DictConfig, output_dir: str) -> tuple[str | None, int]:
    """The checkpoint to resume (None: a fresh run) and its global step, checked against this run."""
    ckpt_path = resolve_ckpt_path(cfg.get("ckpt_path"), output_dir)
    if cfg.get("ckpt_path") == "last" and ckpt_path is None:
        log.info("ckpt_path=last: no checkpoint in %s/checkpoints yet, starting a fresh run", output_dir)
        return None, 0
    if ckpt_path is None:
        return None, 0
    start_step = check_resume_compatible(cfg, ckpt_path)
    log.info("resuming from %s", ckpt_path)
    return ckpt_path, start_step


def _fit(trainer: Any, module: Any, datamodule: Any, ckpt_path: str | None) -> None:
    """``trainer.fit``; on SIGTERM, the exit status schedulers read as "interrupted" after ``last.ckpt``."""
    try:
        trainer.fit(module, datamodule=datamodule, ckpt_path=ckpt_path, weights_only=True)  # SECURITY.md
    except SIGTERMException:
        last = getattr(trainer.checkpoint_callback, "last_model_path", "") or "no checkpoint"
        log.warning(
            "SIGTERM: stopped at global step %d, wrote %s; run the same command with ckpt_path=last "
            "to resume",
            trainer.global_step,
            last,
        )
        raise SystemExit(EXIT_SIGTERM) from None


def _outcome(trainer: Any) -> dict[str, Any]:
    metrics = {
        k: float(v) for k, v in trainer.callback_metrics.items() if getattr(v, "numel", lambda: 1)() == 1
    }
    ckpt_cb = trainer.checkpoint_callback
    return {
        "metrics": metrics,
        "best_model_path": getattr(ckpt_cb, "best_model_path", "") or "",
        "last_model_path": getattr(ckpt_cb, "last_model_path", "") or "",
        "global_step": int(trainer.global_step),
    }


def _evaluate_after(cfg: DictConfig, trainer: Any, result: dict[str, Any]) -> None:
    """``eval_after.enabled``: score the run's best (or last) checkpoint into its directory."""
    ea = cfg.get("eval_after") or {}
    if not (ea.get("enabled", False) and cfg.get("train", True) and trainer.is_global_zero):
        return
    if trainer.fast_dev_run:
        return
    which = ea.get("checkpoint", "best")
    if which not in ("best", "last"):
        raise ValueError(f"eval_after.checkpoint must be 'best' or 'last', got {which!r}")
    ckpt = result[f"{which}_model_path"] or result["last_model_path"]
    if not ckpt:
        raise ValueError("eval_after.enabled=true needs a checkpoint, but this run saved none")
    result["report"] = evaluate_after_training(cfg, ckpt)


def _train(cfg: DictConfig, output_dir: str) -> dict[str, Any]:
    seed_all(int(cfg.seed))
    ckpt_path, start_step = _resume_point(cfg, output_dir)
    if (
        _is_launcher_process()
        and cfg.get("train", True)
        and not OmegaConf.select(cfg, "trainer.fast_dev_run")
    ):
        _record_environment(output_dir, start_step)
    datamodule = build_datamodule(cfg)
    module = build_lit_module(cfg)
    loggers = build_loggers(cfg)
    trainer = build_trainer(cfg, build_callbacks(cfg), loggers)
    for lg in loggers:
        lg.log_hyperparams(
            {"model_name": cfg.get("model_name"), "seed": int(cfg.seed), "task_name": cfg.task_name}
        )
    if cfg.get("train", True):
        _fit(trainer, module, datamodule, ckpt_path)
    result = _outcome(trainer)
    _evaluate_after(cfg, trainer, result)
    if trainer.is_global_zero:
        log.info(
            "run dir %s: global step %d, best checkpoint %s, %s",
            output_dir,
            result["global_step"],
            result["best_model_path"] or "-",
            ", ".join(f"{k}={v:.4f}" for k, v in sorted(result["metrics"].items()) if k.startswith("val/"))
            or "no val metrics",
        )
    return result


def _record_environment(output_dir: str, start_step: int) -> None:
    """Append this start's machine setting to ``<run>/environment.json``; warn when it differs from the
    previous start's in what changes the floats (the resumed run then only approximates an uninterrupted
    one)."""
    from safemap_geo.utils.environment import record_start

    entry, differences = record_start(output_dir, start_step)
    log.info(
        "computing on %s (%s, %d torch threads, torch %s)",
        entry["cpu"],
        entry["cpu_capability"],
        entry["torch_threads"],
        entry["torch"],
    )
    if differences:
        log.warning(
            "resumed at step %d on another setting than the previous start (%s): from here the run computes "
            "other floats than an uninterrupted run would (docs/reliability.md)",
            start_step,
            "; ".join(differences),
        )


def check_resume_compatible(cfg: DictConfig, ckpt_path: str) -> int:
    """Refuse to resume a checkpoint whose network (``model``, ``rig``, ``grid``) was configured differently
    (an option the code gained after the checkpoint was saved counts as the same at its default:
    :func:`~safemap_geo.lit.config_defaults.config_differences`), or whose saved checkpoint-callback paths
    leave its checkpoint folder (``lit.trusted.vet_resume_state``). Returns the checkpoint's global step.

    Raises:
        ValueError: naming the differing keys and how to start over (or the path that leaves the folder).
    """
    ckpt = load_checkpoint(ckpt_path)
    vet_resume_state(ckpt, str(ckpt_path))
    step = int(ckpt.get("global_step", 0) or 0)
    saved = ckpt.get("run_config")
    if not isinstance(saved, dict):
        return step
    current = run_config(cfg)
    keys = [k for k in ("model", "rig", "grid") if k in saved]
    differ = config_differences({k: saved[k] for k in keys}, {k: current.get(k) or {} for k in keys})
    if differ:
        shown = ", ".join(differ[:6]) + (f" and {len(differ) - 6} more" if len(differ) > 6 else "")
        raise ValueError(
            f"ckpt_path={cfg.get('ckpt_path')}: {ckpt_path} was trained with a different "
            f"{'/'.join(dict.fromkeys(d.split('.')[0] for d in differ))} config ({shown}); "
            "resume only the same run (delete that run directory or pick another hydra.run.dir to start over)"
        )
    return step


def evaluate_after_training(cfg: DictConfig, ckpt_path: str) -> dict[str, Any]:
    """``safemap-eval`` on ``ckpt_path`` into this run's directory, with ``cfg.eval_after`` over eval.yaml's
    defaults."""
    from safemap_geo.lit.evaluation import evaluate

    eval_yaml = OmegaConf.load(config_dir() / "eval.yaml")
    options = OmegaConf.merge(
        eval_yaml.eval,
        {k: v for k, v in cfg.eval_after.items() if k not in ("enabled", "split", "checkpoint")},
    )
    # this run's own config names the sample cache and the model class (paths and targets saved in a
    # checkpoint are not followed by safemap-eval, SECURITY.md)
    eval_cfg = OmegaConf.create(
        {
            "ckpt_path": ckpt_path,
            "model_name": cfg.get("model_name"),
            "seed": int(cfg.seed),
            "split": cfg.eval_after.get("split", "test"),
            "data": {
                "seed": eval_yaml.data.seed,  # the benchmark's scenes, not this run's training seed
                "cache_dir": OmegaConf.select(cfg, "data.cache_dir"),
                "root": OmegaConf.select(cfg, "data.root", default=None),
            },
            "eval": options,
            "trusted_models": [str(OmegaConf.select(cfg, "model._target_"))],
            "paths": {"output_dir": str(cfg.paths.output_dir)},
        }
    )
    log.info(
        "eval_after: evaluating %s on the %s split under %s",
        ckpt_path,
        eval_cfg.split,
        list(options.conditions),
    )
    return evaluate(eval_cfg)
