"""The optional outputs of an evaluation, each a switch of the ``eval`` config, written beside report.json:

- ``eval.wedge_split``: AP by wedge group (:mod:`safemap_geo.lit.wedge`) -> ``wedge_<model>[-s<seed>].json``;
- ``eval.save_matches``: every condition's match record -> ``matches_<model>[-s<seed>].npz`` (the paired
  scene bootstrap of :mod:`safemap_geo.eval.bootstrap` reads them);
- ``eval.reconstruction``: G-PVR's per-camera R^2 -> ``reconstruction_<model>[-s<seed>].json``; its zero
  point is the per-(camera, position, channel) mean of the features of the training split of the data module
  the evaluation reads.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from omegaconf import DictConfig

from safemap_geo.lit.feature_swap import training_loader
from safemap_geo.utils.io import atomic_write_json
from safemap_geo.utils.logging import get_logger

__all__ = ["output_tag", "write_extras"]

log = get_logger(__name__)


def output_tag(model_name: str, extra: Mapping[str, Any]) -> str:
    """The file tag of a model's outputs: its name (``/`` -> ``_``) and ``-s<seed>`` for a training seed."""
    return model_name.replace("/", "_") + (f"-s{extra['seed']}" if "seed" in extra else "")


def write_extras(
    result: Any,
    trained: Any,
    datamodule: Any,
    loader: Any,
    cfg: DictConfig,
    model_name: str,
    extra: dict[str, Any],
) -> None:
    """Write the outputs ``cfg.eval`` asks for (module docstring) into ``cfg.paths.output_dir``."""
    out, tag = Path(cfg.paths.output_dir), output_tag(model_name, extra)
    if cfg.eval.get("reconstruction"):
        path = out / f"reconstruction_{tag}.json"
        write_reconstruction(
            trained.model, datamodule, loader, trained.rig.names, cfg.eval, model_name, path, extra
        )
    if cfg.eval.get("wedge_split"):
        write_wedge_split(result, trained.rig, model_name, out / f"wedge_{tag}.json", extra)
    if cfg.eval.get("save_matches"):
        write_matches(result, model_name, out, extra)


def write_wedge_split(result: Any, rig: Any, model_name: str, path: Path, extra: Mapping[str, Any]) -> None:
    """AP by wedge group of every ``missing:<CAM>`` / ``persistent:<CAM>`` condition, logged and written."""
    from safemap_geo.lit.wedge import wedge_scores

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
    atomic_write_json(path, {"model": model_name, **extra, "rows": rows})


def write_matches(result: Any, model_name: str, out: Path, extra: Mapping[str, Any]) -> None:
    """Every condition's match record into ``out/matches_<model>[-s<seed>].npz``."""
    from safemap_geo.eval.bootstrap import match_file_name, write_match_file

    path = write_match_file(
        out / match_file_name(model_name, extra.get("seed")),
        result.matches,
        result.keys,
        {"model": model_name, **extra},
        scenes=result.scenes,
    )
    log.info("match records of %d conditions: %s", len(result.predictions), path)


def write_reconstruction(
    model: Any,
    datamodule: Any,
    loader: Any,
    names: list[str],
    ev: DictConfig,
    model_name: str,
    path: Path,
    extra: Mapping[str, Any],
) -> None:
    """G-PVR's R^2 per camera on ``loader``'s scenes against the complete-view features, logged and written;
    0 is the training split's mean feature per camera, position and channel."""
    from safemap_geo.lit.reconstruction import feature_mean, reconstruction_quality

    reference = feature_mean(
        model, training_loader(datamodule), max_batches=ev.get("reconstruction_reference_batches")
    )
    quality = reconstruction_quality(
        model, loader, names, max_batches=ev.get("max_batches"), reference=reference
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
    atomic_write_json(path, {"model": model_name, **extra, "cameras": quality})
