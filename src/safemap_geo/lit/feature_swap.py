"""``eval.gpvr_swap``: a SafeMap checkpoint scored with G-PVR's output for the missing views swapped
(:mod:`~safemap_geo.models.gpvr_swap`): ``none`` (default), ``mean``, ``oracle_covered`` or ``oracle``.

The rows of a swap other than ``none`` are labelled ``<model_name>@<mode>`` and carry ``gpvr_swap``, so they
sit beside the model's own rows in one report (``none`` - ``mean``: what the reconstruction adds;
``oracle_covered``: the single-frame ceiling). ``mean`` is the per-(camera, position, channel) mean of the
complete-view PV features over ``eval.gpvr_swap_mean_batches`` batches of the training split of the data
module the evaluation reads, the zero point of ``eval.reconstruction``'s R^2.
"""

from __future__ import annotations

from typing import Any

from omegaconf import DictConfig
from torch.utils.data import DataLoader

from safemap_geo.data.batching import collate_samples
from safemap_geo.models.abilities import abilities_of
from safemap_geo.models.gpvr_swap import SWAP_MODES, check_swap_mode
from safemap_geo.utils.logging import get_logger

__all__ = ["SWAP_MODES", "apply_gpvr_swap", "swap_label", "swap_mode", "training_loader"]

log = get_logger(__name__)


def training_loader(datamodule: Any) -> DataLoader:
    """The training split of ``datamodule`` in order, unshuffled, at its batch size (reference statistics)."""
    return DataLoader(
        datamodule.dataset("train"),
        batch_size=datamodule.batch_size,
        shuffle=False,
        collate_fn=collate_samples,
    )


def swap_mode(cfg: DictConfig) -> str:
    """``eval.gpvr_swap`` checked (``none`` when absent), refused together with ``eval.disable_gpvr``."""
    try:
        mode = check_swap_mode(cfg.eval.get("gpvr_swap") or "none")
    except ValueError as e:
        raise ValueError(f"eval.gpvr_swap: {e}") from None
    if mode != "none" and cfg.eval.get("disable_gpvr"):
        raise ValueError(
            f"eval.gpvr_swap={mode} swaps G-PVR's output; it cannot run with eval.disable_gpvr=true"
        )
    return mode


def swap_label(model_name: str, mode: str) -> str:
    """The row label of ``model_name``'s rows under swap ``mode``: the name itself for ``none`` or when it
    already ends in ``@<mode>`` (a study names its swapped runs so), else ``<model_name>@<mode>``."""
    if check_swap_mode(mode) == "none" or model_name.endswith(f"@{mode}"):
        return model_name
    return f"{model_name}@{mode}"


def apply_gpvr_swap(model: Any, cfg: DictConfig, datamodule: Any) -> str:
    """Set ``cfg.eval.gpvr_swap`` on ``model``; returns the mode.

    Raises:
        ValueError: an unknown mode, a model without G-PVR (not a SafeMap, or ``gpvr.enabled=false``) for
            a mode other than ``none``, an oracle mode on a model reading a previous frame.
    """
    from safemap_geo.lit.reconstruction import feature_mean

    mode = swap_mode(cfg)
    if mode == "none":
        return mode
    if not abilities_of(model).reconstructs_views:
        raise ValueError(
            f"eval.gpvr_swap={mode}: ckpt_path={cfg.ckpt_path} is not a SafeMap checkpoint with G-PVR"
        )
    mean = None
    if mode == "mean":
        batches = cfg.eval.get("gpvr_swap_mean_batches")
        mean = feature_mean(model, training_loader(datamodule), max_batches=batches)
    model.set_feature_swap(mode, mean)
    log.info("G-PVR's output for the missing views swapped at inference: %s (eval.gpvr_swap)", mode)
    return mode
