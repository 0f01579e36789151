"""The evaluation engine: score a ``safemap-train`` checkpoint under evaluation conditions.

One call of :func:`evaluate_checkpoint` resolves and reads the checkpoint once (:func:`load_trained`), builds
its rig, grid and data module once, runs the benchmark (:func:`~safemap_geo.lit.benchmark.run_benchmark`)
and writes report.json/md/csv and the pictures; it returns the report together with the predictions, so a
notebook draws them without scoring again. ``safemap-eval``, ``safemap-train``'s evaluation after training,
the ONNX export and the notebooks call this module; none calls another command.

The model, rig, grid and data module are rebuilt from the run config saved in the checkpoint, after every
saved ``_target_`` has been checked against the project's registry (:mod:`safemap_geo.lit.trusted`,
SECURITY.md); ``data.*`` of the evaluation config are merged onto the saved data config. Paths saved in the
checkpoint (``data.cache_dir``, ``model.init_from``) are not followed. The scenes scored do not depend on the
seed a model was trained with: ``data.seed`` (42 in ``eval.yaml``) replaces it, so every model meets the
same benchmark. ``eval.metric``, ``eval.thresholds``, ``eval.range`` and ``eval.also`` choose what is scored
(:mod:`~safemap_geo.lit.scoring`). Rows of ``report.json`` are ``{"model", "condition", "mAP", "AP",
"metric", "thresholds", "range", "split", "checkpoint", "step", "data_seed"}`` (and ``metrics``, the further
metrics asked for; ``gpvr_swap`` with the model labelled ``<model>@<mode>`` under ``eval.gpvr_swap``,
:mod:`~safemap_geo.lit.feature_swap`) (``checkpoint``: the file's stem, ``last`` or ``best``); rows of
other models already in the run directory's report are kept (``eval.append``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, NamedTuple

import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from safemap_geo.lit.checkpoint import find_checkpoint, load_checkpoint
from safemap_geo.lit.trusted import TRUSTED_TARGETS, TrustedTarget, vet_run_config
from safemap_geo.models.abilities import abilities_of
from safemap_geo.utils.logging import get_logger

__all__ = [
    "SPLITS",
    "Evaluation",
    "Trained",
    "corruption_options",
    "eval_data_config",
    "evaluate",
    "evaluate_checkpoint",
    "load_trained",
    "resolve_eval_checkpoint",
    "with_gt_window",
]

log = get_logger(__name__)

#: the splits a checkpoint is scored on: ``test`` (nothing is selected on it) or ``val`` (what selects
#: ``best.ckpt`` and hyper-parameters)
SPLITS: tuple[str, ...] = ("test", "val")
_REQUIRED = "ckpt_path is required: safemap-eval ckpt_path=<checkpoint file or training run directory>"


class Trained(NamedTuple):
    """A checkpoint read once: its file, the network (eval mode), the vetted run config, the raw checkpoint
    and the rig and grid it was trained with."""

    path: Path
    model: torch.nn.Module
    saved: DictConfig
    ckpt: dict[str, Any]
    rig: Any
    grid: Any


class Evaluation(NamedTuple):
    """What :func:`evaluate_checkpoint` scored: the written ``report``, the
    :class:`~safemap_geo.lit.benchmark.BenchmarkResult` (per-condition predictions and the GT, for pictures),
    the row label, and the checkpoint's rig and grid."""

    report: dict[str, Any]
    result: Any
    model_name: str
    rig: Any
    grid: Any


def resolve_eval_checkpoint(ckpt_path: Any) -> Path:
    """A checkpoint file from ``ckpt_path``: a ``.ckpt`` file, or a run directory (best.ckpt, else
    last.ckpt)."""
    if ckpt_path is None or str(ckpt_path).strip() in ("", "???", "null", "None"):
        raise ValueError(_REQUIRED)
    return find_checkpoint(str(ckpt_path), prefer=("best", "last"))


def _load_weights(model: torch.nn.Module, ckpt: dict[str, Any], path: Path) -> None:
    state = ckpt.get("state_dict")
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise ValueError(f"ckpt_path={path}: state_dict is not a mapping of tensors")
    state = {k.removeprefix("model."): v for k, v in state.items() if k.startswith("model.")}
    try:
        model.load_state_dict(state, strict=True)
    except RuntimeError as e:
        raise ValueError(f"ckpt_path={path}: weights do not fit the saved model config: {e}") from None


def load_trained(ckpt_path: Any, trusted_models: Any = ()) -> Trained:
    """Read a ``safemap-train`` checkpoint (a file or a run directory) and rebuild what it was trained with.

    The checkpoint is data (SECURITY.md): it is read with ``weights_only=True``, and its saved ``model``,
    ``rig``, ``grid`` and ``data`` sections are checked against
    :data:`safemap_geo.lit.trusted.TRUSTED_TARGETS` (plus ``trusted_models``, model targets the user's own
    config trusts) before anything is built; path arguments in them (``model.init_from``, ``data.cache_dir``)
    are dropped from the returned config.

    Raises:
        UntrustedConfigError: (a ValueError) a saved target outside the registry; nothing was called.
        ValueError: unreadable / unsafe file, no saved run config, weights that do not fit.
    """
    path = resolve_eval_checkpoint(ckpt_path)
    ckpt = load_checkpoint(path)
    run_cfg = ckpt.get("run_config")
    if not isinstance(run_cfg, dict) or "model" not in run_cfg:
        raise ValueError(
            f"ckpt_path={path}: checkpoint has no saved run config (not written by safemap-train)"
        )
    vetted, dropped = vet_run_config(run_cfg, str(path), trusted_models=list(trusted_models or ()))
    if dropped:
        log.info(
            "%s: saved paths not followed (give them in this run's config): %s", path, ", ".join(dropped)
        )
    saved = OmegaConf.create(vetted)
    model = instantiate(saved.model)
    if not isinstance(model, torch.nn.Module):
        raise ValueError(
            f"ckpt_path={path}: model._target_={saved.model._target_} did not build a torch module"
        )
    _load_weights(model, ckpt, path)
    model.eval()
    log.info("loaded %s (global step %s)", path, ckpt.get("global_step"))
    return Trained(path, model, saved, ckpt, instantiate(saved.rig), instantiate(saved.grid))


def check_split(split: Any) -> str:
    """``split`` if it is one of :data:`SPLITS`, else ValueError."""
    if split not in SPLITS:
        raise ValueError(f"split must be one of {list(SPLITS)}, got {split!r}")
    return str(split)


def eval_data_config(saved: DictConfig, cfg: DictConfig) -> DictConfig:
    """The checkpoint's data config with the evaluation config's non-null ``data`` entries over it.

    ``data.seed`` replaces the training seed, so every model is scored on the same scenes whatever seed it
    was trained with; a data module without a ``seed`` keeps none. ``eval.batch_size`` and
    ``eval.num_workers``, when given, set the loaders'.
    """
    given = OmegaConf.to_container(cfg.get("data") or OmegaConf.create({}), resolve=True)
    given = {k: v for k, v in given.items() if v is not None and (k != "seed" or "seed" in saved.data)}
    data_cfg = OmegaConf.merge(saved.data, given)
    path_args = TRUSTED_TARGETS.get(str(data_cfg.get("_target_")), TrustedTarget("data")).path_args
    if "root" in path_args and data_cfg.get("root") is None:
        raise ValueError(
            f"data.root is required: the checkpoint was trained on {data_cfg._target_}; give "
            "data.root=<dataset root> (paths saved in a checkpoint are not followed, SECURITY.md)"
        )
    for key in ("batch_size", "num_workers"):
        if cfg.eval.get(key) is not None:
            data_cfg[key] = cfg.eval[key]
    if int(data_cfg.batch_size) < 1:
        raise ValueError(f"eval.batch_size / data.batch_size must be positive, got {data_cfg.batch_size}")
    return data_cfg


def corruption_options(ev: DictConfig, saved: DictConfig) -> dict[str, Any]:
    """``corrupt`` options from ``eval.corruption`` (protocol, resolution, native_size; null native_size: the
    saved rig preset's native camera size, e.g. 900 x 1600 for nuScenes)."""
    from safemap_geo.data.corrupt.mapbench import DEFAULT_PROTOCOL, check_protocol
    from safemap_geo.lit.factories import native_image_size

    opts = ev.get("corruption") or {}
    native = opts.get("native_size")
    if native is None:
        native = native_image_size(str(saved.get("rig", {}).get("preset", "nuscenes")))
    return {
        "protocol": check_protocol(str(opts.get("protocol", DEFAULT_PROTOCOL))),
        "resolution": str(opts.get("resolution", "scaled")),
        "native_size": tuple(int(v) for v in native),
    }


def _without_reconstruction(trained: Trained, cfg: DictConfig) -> None:
    """``eval.disable_gpvr=true``: the SafeMap model runs without G-PVR (the available views alone)."""
    if not abilities_of(trained.model).reconstructs_views:
        raise ValueError(
            f"eval.disable_gpvr=true: ckpt_path={cfg.ckpt_path} is not a SafeMap checkpoint with G-PVR"
        )
    trained.model.disable_reconstruction()
    log.info("G-PVR switched off at inference (eval.disable_gpvr)")


def with_gt_window(data_cfg: DictConfig, window: Any) -> DictConfig:
    """The data config with its GT extracted in ``window`` (``eval.range``): SynthRoad's
    ``dataset_kwargs.window``; other data modules keep their own window (their GT is then clipped to the
    range, so a range beyond it scores the part they cover)."""
    if not str(data_cfg.get("_target_", "")).endswith("SynthRoadDataModule"):
        log.info(
            "eval.range: %s extracts GT in its own window; GT is clipped to the range", data_cfg._target_
        )
        return data_cfg
    extra = {"dataset_kwargs": {"window": [list(window[0]), list(window[1])]}}
    return OmegaConf.merge(data_cfg, OmegaConf.create(extra))


def _row_extra(trained: Trained, data_cfg: DictConfig, split: str) -> dict[str, Any]:
    """What every row names: the split, the checkpoint (``last``: the end of training; ``best``: selected
    on val/mAP), its step, the scenes' seed and the training seed (a report pools a model's seeds)."""
    extra = {"split": split, "checkpoint": trained.path.stem, "step": int(trained.ckpt.get("global_step", 0))}
    if data_cfg.get("seed") is not None:
        extra["data_seed"] = int(data_cfg.seed)
    if trained.saved.get("seed") is not None:
        extra["seed"] = int(trained.saved.seed)
    import hashlib  # the draw: the reference (a digest of init_from as saved; not read) and the seed

    init_from = ((trained.ckpt.get("run_config") or {}).get("model") or {}).get("init_from")
    if init_from not in (None, "", "null", "None"):
        extra["reference"] = hashlib.sha256(str(init_from).encode()).hexdigest()[:12]
    if trained.path.parent.name == "checkpoints":  # the training run folder
        extra["train_run"] = trained.path.parent.parent.name
    return extra


def evaluate_checkpoint(cfg: DictConfig, trained: Trained | None = None) -> Evaluation:
    """Benchmark ``cfg.ckpt_path`` (or the already loaded ``trained``) under ``cfg.eval``; write the report
    and pictures into ``cfg.paths.output_dir``; return them with the predictions."""
    from safemap_geo.lit.benchmark import run_benchmark
    from safemap_geo.lit.conditions import expand_conditions
    from safemap_geo.lit.eval_outputs import write_extras
    from safemap_geo.lit.feature_swap import apply_gpvr_swap, swap_label, swap_mode
    from safemap_geo.lit.reporting import write_eval_outputs
    from safemap_geo.lit.scoring import scoring_from_config
    from safemap_geo.utils.seeding import seed_all

    if trained is None and OmegaConf.is_missing(cfg, "ckpt_path"):
        raise ValueError(_REQUIRED)
    split = check_split(cfg.get("split", "test"))
    seed_all(int(cfg.seed))
    trained = trained or load_trained(cfg.ckpt_path, trusted_models=cfg.get("trusted_models") or ())
    model_name = str(cfg.get("model_name") or trained.saved.get("model_name") or "baseline")
    swap_mode(cfg)  # a bad eval.gpvr_swap fails before the data are built
    if cfg.eval.get("disable_gpvr"):
        _without_reconstruction(trained, cfg)
    conditions = expand_conditions(list(cfg.eval.conditions), trained.rig.names)
    scoring = scoring_from_config(cfg.eval, (trained.grid.x_range, trained.grid.y_range))
    data_cfg = eval_data_config(trained.saved, cfg)
    if scoring.window is not None:
        data_cfg = with_gt_window(data_cfg, scoring.window)
    datamodule = instantiate(data_cfg)
    datamodule.setup("validate" if split == "val" else "test")
    loader = datamodule.val_dataloader() if split == "val" else datamodule.test_dataloader()
    swap = apply_gpvr_swap(trained.model, cfg, datamodule)
    model_name = swap_label(model_name, swap)
    result = run_benchmark(
        trained.model,
        loader,
        conditions,
        trained.rig.names,
        trained.grid,
        seed=int(cfg.eval.seed),
        split=split,
        top_k=int(cfg.eval.get("top_k", trained.saved.get("module", {}).get("top_k", 50))),
        max_batches=cfg.eval.get("max_batches"),
        corruption=corruption_options(cfg.eval, trained.saved),
        keep_matches=bool(cfg.eval.get("save_matches")),
        previous_frame=str(cfg.eval.get("previous_frame", "keep")),
        scoring=scoring,
    )
    extra = {**_row_extra(trained, data_cfg, split), **({"gpvr_swap": swap} if swap != "none" else {})}
    write_extras(result, trained, datamodule, loader, cfg, model_name, extra)
    out = Path(cfg.paths.output_dir)
    report = write_eval_outputs(result, model_name, out, trained.grid, cfg.eval, extra=extra)
    return Evaluation(report, result, model_name, trained.rig, trained.grid)


def evaluate(cfg: DictConfig) -> dict[str, Any]:
    """Benchmark ``cfg.ckpt_path``; writes the report into ``cfg.paths.output_dir`` and returns it."""
    return evaluate_checkpoint(cfg).report
