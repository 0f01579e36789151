"""``safemap-eval``: benchmark a checkpoint under evaluation conditions; write report.json/md/csv and PNGs.

Examples::

    safemap-eval ckpt_path=runs/train/<run>                       # best.ckpt (else last.ckpt), test split
    safemap-eval ckpt_path=runs/train/<run> split=val             # the validation split (what selection used)
    safemap-eval ckpt_path=runs/x/checkpoints/last.ckpt eval.conditions=[full,missing,random,corruption]
    safemap-eval ckpt_path=runs/demo/baseline hydra.run.dir=runs/demo   # add rows to runs/demo/report.json

The model, rig, grid and data module are rebuilt from the run config that ``safemap-train`` saved in the
checkpoint, after every saved ``_target_`` has been checked against the project's registry
(:mod:`safemap_geo.lit.trusted`, SECURITY.md); ``data.*`` overrides are merged onto the saved data config.
Paths saved in the checkpoint (``data.cache_dir``, ``model.init_from``) are not followed: give
``data.cache_dir=...`` to use a sample cache. The scenes scored do not depend on the seed a model was
trained with: ``data.seed`` (default 42) replaces it, so every model meets the same benchmark. Rows of
``report.json`` are ``{"model", "condition", "mAP", "AP", "split", "checkpoint", "step", "data_seed"}``
(``checkpoint``: the file's stem, ``last`` or ``best``; ``data_seed``: the scenes' seed); the default split
is ``test``, on which nothing is selected (``best.ckpt`` and hyper-parameters are chosen on ``val``); one
report holds one split of one scene seed; rows of other models already in the run directory's report are
kept (``eval.append``), so one report compares a baseline and SafeMap.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, NamedTuple

import hydra
from omegaconf import DictConfig, OmegaConf

from safemap_geo.utils.logging import get_logger, route_lightning_logs
from safemap_geo.utils.paths import config_dir

__all__ = ["Evaluation", "evaluate", "evaluate_checkpoint", "load_model", "main", "resolve_eval_checkpoint"]

log = get_logger("safemap_geo.cli.evaluate")


def resolve_eval_checkpoint(ckpt_path: Any) -> Path:
    """A checkpoint file from ``ckpt_path``: a ``.ckpt`` file, or a run directory (best.ckpt, else
    last.ckpt)."""
    from safemap_geo.lit.checkpoint import find_checkpoint

    if ckpt_path is None or str(ckpt_path).strip() in ("", "???", "null", "None"):
        raise ValueError(
            "ckpt_path is required: safemap-eval ckpt_path=<checkpoint file or training run directory>"
        )
    return find_checkpoint(str(ckpt_path), prefer=("best", "last"))


def load_model(ckpt_path: Any, trusted_models: Any = ()) -> tuple[Any, DictConfig, dict[str, Any]]:
    """``(model in eval mode, saved run config, checkpoint)`` from a ``safemap-train`` checkpoint.

    The checkpoint is data (SECURITY.md): it is read with ``weights_only=True``, and its saved ``model``,
    ``rig``, ``grid`` and ``data`` sections are checked against
    :data:`safemap_geo.lit.trusted.TRUSTED_TARGETS` (plus ``trusted_models``, model targets the user's own
    config trusts) before anything is built; path arguments in them (``model.init_from``, ``data.cache_dir``)
    are dropped from the returned config.

    Raises:
        UntrustedConfigError: (a ValueError) a saved target outside the registry; nothing was called.
        ValueError: unreadable / unsafe file, no saved run config, weights that do not fit.
    """
    import torch
    from hydra.utils import instantiate

    from safemap_geo.lit.checkpoint import load_checkpoint
    from safemap_geo.lit.trusted import vet_run_config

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
            "%s: saved paths not followed (give them in this run's config to use them): %s",
            path,
            ", ".join(dropped),
        )
    saved = OmegaConf.create(vetted)
    model = instantiate(saved.model)
    if not isinstance(model, torch.nn.Module):
        raise ValueError(
            f"ckpt_path={path}: model._target_={saved.model._target_} did not build a torch module"
        )
    state = ckpt.get("state_dict")
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise ValueError(f"ckpt_path={path}: state_dict is not a mapping of tensors")
    state = {k.removeprefix("model."): v for k, v in state.items() if k.startswith("model.")}
    try:
        model.load_state_dict(state, strict=True)
    except RuntimeError as e:
        raise ValueError(f"ckpt_path={path}: weights do not fit the saved model config: {e}") from None
    model.eval()
    log.info("loaded %s (global step %s)", path, ckpt.get("global_step"))
    return model, saved, ckpt


def _eval_data_config(saved: DictConfig, cfg: DictConfig) -> DictConfig:
    """The checkpoint's data config with eval.yaml's non-null ``data`` entries over it.

    ``data.seed`` (default 42) replaces the training seed, so every model is scored on the same scenes
    whatever seed it was trained with; a data module without a ``seed`` keeps none.
    """
    from safemap_geo.lit.trusted import TRUSTED_TARGETS, TrustedTarget

    split = cfg.get("split", "val")
    if split not in ("val", "test"):
        raise ValueError(f"split must be 'val' or 'test', got {split!r}")
    given = OmegaConf.to_container(cfg.get("data") or OmegaConf.create({}), resolve=True)
    given = {k: v for k, v in given.items() if v is not None and (k != "seed" or "seed" in saved.data)}
    data_cfg = OmegaConf.merge(saved.data, given)
    if (
        "root" in TRUSTED_TARGETS.get(str(data_cfg.get("_target_")), TrustedTarget("data")).path_args
        and data_cfg.get("root") is None
    ):
        raise ValueError(
            f"data.root is required: the checkpoint was trained on {data_cfg._target_}; give "
            "data.root=<dataset root> (paths saved in a checkpoint are not followed, SECURITY.md)"
        )
    ev = cfg.eval
    if ev.get("batch_size") is not None:
        data_cfg.batch_size = ev.batch_size
    if ev.get("num_workers") is not None:
        data_cfg.num_workers = ev.num_workers
    if int(data_cfg.batch_size) < 1:
        raise ValueError(f"eval.batch_size / data.batch_size must be positive, got {data_cfg.batch_size}")
    return data_cfg


def _eval_dataloader(data_cfg: DictConfig, split: str) -> Any:
    from hydra.utils import instantiate

    dm = instantiate(data_cfg)
    dm.setup("validate" if split == "val" else "test")
    return dm.val_dataloader() if split == "val" else dm.test_dataloader()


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


def _train_loader(saved: DictConfig, cfg: DictConfig) -> Any:
    """An unshuffled loader over the training split of the saved data config (reference statistics)."""
    from hydra.utils import instantiate
    from torch.utils.data import DataLoader

    from safemap_geo.data import collate_samples

    data_cfg = OmegaConf.merge(saved.data, {"num_workers": 0, "cache_dir": cfg.data.get("cache_dir")})
    dm = instantiate(data_cfg)
    return DataLoader(
        dm.dataset("train"), batch_size=int(data_cfg.batch_size), shuffle=False, collate_fn=collate_samples
    )


class Evaluation(NamedTuple):
    """What :func:`evaluate_checkpoint` scored: the written ``report``, the
    :class:`~safemap_geo.lit.benchmark.BenchmarkResult` (per-condition predictions and the GT, for pictures),
    the row label, and the checkpoint's rig and grid."""

    report: dict[str, Any]
    result: Any
    model_name: str
    rig: Any
    grid: Any


def evaluate(cfg: DictConfig) -> dict[str, Any]:
    """Benchmark ``cfg.ckpt_path``; writes the report into ``cfg.paths.output_dir`` and returns it."""
    return evaluate_checkpoint(cfg).report


def evaluate_checkpoint(cfg: DictConfig) -> Evaluation:
    """:func:`evaluate`, returning the benchmark's predictions with the report (notebooks draw them)."""
    if OmegaConf.is_missing(cfg, "ckpt_path"):
        raise ValueError(
            "ckpt_path is required: safemap-eval ckpt_path=<checkpoint file or training run directory>"
        )
    ckpt_file = resolve_eval_checkpoint(cfg.ckpt_path)
    from hydra.utils import instantiate

    from safemap_geo.lit.benchmark import run_benchmark
    from safemap_geo.lit.conditions import expand_conditions
    from safemap_geo.lit.reporting import write_eval_outputs
    from safemap_geo.utils.seeding import seed_all

    seed_all(int(cfg.seed))
    model, saved, ckpt = load_model(cfg.ckpt_path, trusted_models=cfg.get("trusted_models") or ())
    model_name = cfg.get("model_name") or saved.get("model_name") or "baseline"
    if cfg.eval.get("disable_gpvr"):
        if getattr(model, "gpvr", None) is None:
            raise ValueError(
                f"eval.disable_gpvr=true: ckpt_path={cfg.ckpt_path} is not a SafeMap checkpoint with G-PVR"
            )
        model.gpvr = None  # SafeMap then lifts the available views only (the masked-mean path)
        log.info("G-PVR switched off at inference (eval.disable_gpvr)")
    grid = instantiate(saved.grid)
    rig = instantiate(saved.rig)
    conditions = expand_conditions(list(cfg.eval.conditions), rig.names)
    data_cfg = _eval_data_config(saved, cfg)
    loader = _eval_dataloader(data_cfg, str(cfg.get("split", "val")))
    top_k = int(cfg.eval.get("top_k", saved.get("module", {}).get("top_k", 50)))
    result = run_benchmark(
        model,
        loader,
        conditions,
        rig.names,
        grid,
        seed=int(cfg.eval.seed),
        split=cfg.split,
        top_k=top_k,
        max_batches=cfg.eval.get("max_batches"),
        corruption=corruption_options(cfg.eval, saved),
        keep_matches=bool(cfg.eval.get("save_matches")),
        previous_frame=str(cfg.eval.get("previous_frame", "keep")),
    )
    # every row names what it was scored on: the split and the checkpoint (last = end of training, best =
    # selected on val/mAP, so only a test-split row of a best checkpoint is free of that selection)
    extra = {"split": str(cfg.split), "checkpoint": ckpt_file.stem, "step": int(ckpt.get("global_step", 0))}
    if data_cfg.get("seed") is not None:  # the scenes scored (one benchmark: the same for every model)
        extra["data_seed"] = int(data_cfg.seed)
    if saved.get("seed") is not None:  # the training seed: a report pools a model's seeds (mean ± std)
        extra["seed"] = int(saved.seed)
    if cfg.eval.get("reconstruction"):
        _write_reconstruction(
            model, loader, rig.names, cfg, model_name, extra, saved
        )  # the same scenes, one loader
    if cfg.eval.get("wedge_split"):
        _write_wedge_split(result, rig, cfg, model_name, extra)
    if cfg.eval.get("save_matches"):
        _write_matches(result, cfg, model_name, extra)
    report = write_eval_outputs(result, model_name, Path(cfg.paths.output_dir), grid, cfg.eval, extra=extra)
    return Evaluation(report, result, str(model_name), rig, grid)


def _tag(model_name: str, extra: dict[str, Any]) -> str:
    return model_name.replace("/", "_") + (f"-s{extra['seed']}" if "seed" in extra else "")


def _write_wedge_split(
    result: Any, rig: Any, cfg: DictConfig, model_name: str, extra: dict[str, Any]
) -> None:
    """``eval.wedge_split=true``: AP by wedge group (:mod:`safemap_geo.lit.wedge`) into
    ``wedge_<model>[-s<seed>].json``."""
    from safemap_geo.lit.wedge import wedge_scores
    from safemap_geo.utils.io import atomic_write_json

    rows = wedge_scores(result, rig)
    if not rows:
        raise ValueError(
            "eval.wedge_split=true needs a missing:<CAM> or persistent:<CAM> condition in eval.conditions"
        )
    lines = [f"AP by wedge group of {model_name} (mAP %, GT instances):"]
    for r in rows:
        value = "     -" if r["mAP"] is None else f"{100 * r['mAP']:6.1f}"
        lines.append(f"  {r['condition']:28s} {r['group']:15s} {value}  ({r['num_gt']})")
    log.info("\n".join(lines))
    atomic_write_json(
        Path(cfg.paths.output_dir) / f"wedge_{_tag(model_name, extra)}.json",
        {"model": model_name, **extra, "rows": rows},
    )


def _write_matches(result: Any, cfg: DictConfig, model_name: str, extra: dict[str, Any]) -> None:
    """``eval.save_matches=true``: every condition's match record into ``matches_<model>[-s<seed>].npz``."""
    from safemap_geo.eval.bootstrap import match_file_name, write_match_file

    path = write_match_file(
        Path(cfg.paths.output_dir) / match_file_name(model_name, extra.get("seed")),
        result.matches,
        result.keys,
        {"model": model_name, **extra},
        scenes=result.scenes,
    )
    log.info("match records of %d conditions: %s", len(result.predictions), path)


def _write_reconstruction(
    model: Any,
    loader: Any,
    names: list[str],
    cfg: DictConfig,
    model_name: str,
    extra: dict[str, Any],
    saved: DictConfig,
) -> None:
    """``eval.reconstruction=true``: G-PVR's per-camera R^2 into
    ``reconstruction_<model_name>[-s<seed>].json``; the zero point is the per-(camera, position, channel) mean
    of the training split's features."""
    from safemap_geo.lit.reconstruction import feature_mean, reconstruction_quality
    from safemap_geo.utils.io import atomic_write_json

    reference = feature_mean(
        model, _train_loader(saved, cfg), max_batches=cfg.eval.get("reconstruction_reference_batches")
    )
    quality = reconstruction_quality(
        model, loader, names, max_batches=cfg.eval.get("max_batches"), reference=reference
    )
    lines = [
        f"G-PVR reconstruction of {model_name} (R^2 vs the complete-view features; 0 = the training mean "
        "per camera, position and channel):"
    ]
    lines += [
        f"  {cam:18s} G-PVR {q['r2_gpvr']:7.3f}   mean of the other views {q['r2_mean_of_views']:7.3f}"
        for cam, q in quality.items()
    ]
    log.info("\n".join(lines))
    atomic_write_json(
        Path(cfg.paths.output_dir) / f"reconstruction_{_tag(model_name, extra)}.json",
        {"model": model_name, **extra, "cameras": quality},
    )


@hydra.main(version_base="1.3", config_path=str(config_dir()), config_name="eval")
def main(cfg: DictConfig) -> None:
    from safemap_geo.cli.errors import user_errors

    route_lightning_logs()
    with user_errors():
        evaluate(cfg)


if __name__ == "__main__":
    main()
