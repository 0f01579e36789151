"""How well G-PVR rebuilds a missing camera's perspective-view features
(``safemap-eval eval.reconstruction=true``).

For every camera ``m`` and every sample, ``m`` alone is marked missing; G-PVR's reconstruction of ``m`` and,
as a reference, the mean of the five other views' feature maps (the paper's Mean-PVR) are compared with
``m``'s features from the complete images (what ``L_rec`` trains towards). The score is the coefficient of
determination over the evaluated set,

    R^2 = 1 - sum (rec - target)^2 / sum (target - mean_c(target))^2,

with ``mean_c`` a reference that does not look at the input: by default (``reference``) the per-(camera,
position, channel) mean of the training split's complete-view features (:func:`feature_mean`), which already
knows what a camera typically sees where (sky at the top, road at the bottom), so 0 is what an input-blind
prediction scores; without a reference, the per-channel mean of the target over the evaluated set (a lower
bar:
it ignores the position). 1 is a perfect reconstruction, below 0 is worse than the reference.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import torch
from torch import nn

from safemap_geo.lit import metrics
from safemap_geo.models.abilities import abilities_of

__all__ = ["feature_mean", "reconstruction_quality"]


def feature_mean(
    model: Any, loader: Iterable[Mapping[str, Any]], max_batches: int | None = None
) -> torch.Tensor:
    """The mean (N, C, h, w) float64 of the model's complete-view PV features over a loader (the training
    split).

    Raises:
        ValueError: the loader yields no batch.
    """
    total, count = None, 0
    with torch.inference_mode():
        for i, batch in enumerate(loader):
            if max_batches is not None and i >= int(max_batches):
                break
            pv = model.extract_pv(batch["images"]).double()
            total = pv.sum(0) if total is None else total + pv.sum(0)
            count += pv.shape[0]
    if total is None:
        raise ValueError("feature_mean: the data loader yielded no batch")
    return total / count


def reconstruction_quality(
    model: Any,
    loader: Iterable[Mapping[str, Any]],
    names: Sequence[str],
    max_batches: int | None = None,
    reference: torch.Tensor | None = None,
) -> dict[str, dict[str, float]]:
    """Per camera ``{"r2_gpvr", "r2_mean_of_views", "mse_gpvr", "cells", "zero_point"}``, plus ``"all"``
    pooling the cameras.

    Args:
        model: a SafeMap with G-PVR (``extract_pv`` and ``reconstruct``), in eval mode.
        loader: batches with ``images`` (B, N, 3, H, W); their own view masks are ignored (complete images).
        names: the N camera names (rig order).
        max_batches: stop after this many batches (None: all).
        reference: (N, C, h, w) the R^2 zero point (:func:`feature_mean` of the training split); None: the
            per-channel mean of the evaluated targets.

    Raises:
        ValueError: the model has no G-PVR, or the loader yields no batch.
    """
    if not abilities_of(model).reconstructs_views or model.gpvr.sampler is None:
        raise ValueError(
            "eval.reconstruction: needs a SafeMap checkpoint whose G-PVR attends (not gpvr.sampler=mean "
            "or gpvr.enabled=false)"
        )
    stats: dict[int, dict[str, torch.Tensor | float]] = {}
    with torch.inference_mode():
        for bi, batch in enumerate(loader):
            if max_batches is not None and bi >= int(max_batches):
                break
            _accumulate(model, batch, len(names), reference, stats)
    if not stats:
        raise ValueError("eval.reconstruction: the data loader yielded no batch")
    return _summary(stats, names, reference is not None)


def _accumulate(
    model: nn.Module,
    batch: dict,
    n: int,
    reference: torch.Tensor | None,
    stats: dict[int, dict[str, torch.Tensor | float]],
) -> None:
    """Add one batch's sums (per camera, each reconstructed from the other N - 1 views) to ``stats``."""
    images = batch["images"]
    model.validate(images, None)
    given = metrics.calibration_inputs(batch, images.device)
    calibration = model.calibration(given.get("intrinsics"), given.get("ego_T_cam"), images.shape[0])
    pv_model = model.extract_pv(images)  # (B, N, C, h, w), complete views
    pv = pv_model.double()  # statistics in float64
    if reference is not None and tuple(reference.shape) != tuple(pv.shape[1:]):
        raise ValueError(
            f"reconstruction_quality: reference must be (N, C, h, w) = {tuple(pv.shape[1:])}, "
            f"got {tuple(reference.shape)}"
        )
    b = pv.shape[0]
    for cam in range(n):
        mask = torch.ones(b, n, dtype=torch.bool, device=pv.device)
        mask[:, cam] = False
        rec = model.reconstruct(pv_model, mask, calibration).features.double()  # (B, C, h, w)
        target = pv[:, cam]
        mean_views = (pv.sum(1) - target) / (n - 1)
        s = stats.setdefault(
            cam, {"sum": 0.0, "sumsq": 0.0, "count": 0.0, "sse": 0.0, "sse_mean": 0.0, "sst_ref": 0.0}
        )
        if reference is not None:
            s["sst_ref"] += float((target - reference[cam].to(target)).square().sum())
        s["sum"] = s["sum"] + target.sum(dim=(0, 2, 3))
        s["sumsq"] = s["sumsq"] + target.square().sum(dim=(0, 2, 3))
        s["count"] += target.numel() / target.shape[1]
        s["sse"] += float((rec - target).square().sum())
        s["sse_mean"] += float((mean_views - target).square().sum())


def _summary(
    stats: dict[int, dict[str, torch.Tensor | float]], names: Sequence[str], has_reference: bool
) -> dict[str, dict[str, float]]:
    """R^2 and MSE per camera and pooled (``all``) from the accumulated sums."""
    out: dict[str, dict[str, float]] = {}
    total = {"sse": 0.0, "sse_mean": 0.0, "sst": 0.0, "cells": 0.0}
    zero = "training mean per camera, position and channel" if has_reference else "per-channel mean"
    for cam, s in stats.items():
        sst = s["sst_ref"] if has_reference else float((s["sumsq"] - s["sum"].square() / s["count"]).sum())
        cells = s["count"] * s["sum"].numel()
        out[names[cam]] = {
            "r2_gpvr": 1.0 - s["sse"] / sst,
            "r2_mean_of_views": 1.0 - s["sse_mean"] / sst,
            "mse_gpvr": s["sse"] / cells,
            "cells": cells,
            "zero_point": zero,
        }
        for key, value in (("sse", s["sse"]), ("sse_mean", s["sse_mean"]), ("sst", sst), ("cells", cells)):
            total[key] += value
    out["all"] = {
        "r2_gpvr": 1.0 - total["sse"] / total["sst"],
        "r2_mean_of_views": 1.0 - total["sse_mean"] / total["sst"],
        "mse_gpvr": total["sse"] / total["cells"],
        "cells": total["cells"],
        "zero_point": zero,
    }
    return out
