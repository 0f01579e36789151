"""Feature-swap evaluation: G-PVR's reconstruction of the missing views replaced at inference.

What a SafeMap's map network makes of a missing view depends on what G-PVR puts in its slot. Swapping that
for known features measures how much of the gain is the reconstruction itself, and what a perfect one
would give on the rig. ``mode`` is one of :data:`SWAP_MODES`:

- ``none``: G-PVR's output, untouched;
- ``mean``: the training split's mean complete-view feature per camera, position and channel, the
  reconstruction that knows nothing of the scene (R^2 = 0 of ``eval.reconstruction``);
- ``oracle_covered``: the missing view's true features (the model's own PV features of the complete image)
  at the feature pixels whose ground point an available camera sees
  (:func:`~safemap_geo.geometry.covisibility.ground_covisibility`), G-PVR's output elsewhere: the most a
  single-frame reconstruction can know;
- ``oracle``: the true features everywhere.

The oracle modes read the truth from the missing slots of the PV features given to the model, which G-PVR
itself never reads: the caller passes the complete images' features there.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from safemap_geo.geometry.covisibility import ground_covisibility
from safemap_geo.geometry.rig import CameraRig
from safemap_geo.models.calibration import BatchCalibration, LRUCache, rig_fingerprint

__all__ = [
    "SWAP_MODES",
    "FeatureSwap",
    "check_swap_mode",
    "covered_by_available",
    "feature_swap_for",
    "swap_reconstruction",
]

#: the feature-swap modes, ``none`` first (module docstring)
SWAP_MODES: tuple[str, ...] = ("none", "mean", "oracle_covered", "oracle")
#: the modes that read the missing views' true features
ORACLE_MODES: tuple[str, ...] = ("oracle_covered", "oracle")


def check_swap_mode(mode: Any) -> str:
    """``mode`` if it is one of :data:`SWAP_MODES`, else ValueError naming them."""
    if mode not in SWAP_MODES:
        raise ValueError(f"unknown G-PVR swap mode {mode!r}; choose one of {list(SWAP_MODES)}")
    return str(mode)


def covered_by_available(covisibility: torch.Tensor, view_mask: torch.Tensor) -> torch.Tensor:
    """The feature pixels of each camera whose ground point some available camera sees.

    Args:
        covisibility: (N, N, h, w) or (B, N, N, h, w) bool, ``[m, n]`` = camera ``n`` sees camera ``m``'s
            ground at that pixel (:func:`~safemap_geo.geometry.covisibility.ground_covisibility`).
        view_mask: (B, N) bool, True = available.

    Returns:
        (B, N, h, w) bool.
    """
    cov = covisibility if covisibility.ndim == 5 else covisibility[None]
    if cov.ndim != 5 or cov.dtype != torch.bool or cov.shape[1] != cov.shape[2]:
        raise ValueError(
            f"covered_by_available: covisibility must be (B, N, N, h, w) bool, got {tuple(cov.shape)}"
        )
    if view_mask.ndim != 2 or view_mask.dtype != torch.bool or view_mask.shape[1] != cov.shape[1]:
        raise ValueError(
            f"covered_by_available: view_mask must be (B, {cov.shape[1]}) bool, got {tuple(view_mask.shape)}"
        )
    return (cov & view_mask.to(cov.device)[:, None, :, None, None]).any(dim=2)


def _check_swap(rec_pv, true_pv, view_mask, mode, mean, covered) -> None:
    if rec_pv.ndim != 5:
        raise ValueError(f"swap_reconstruction: rec_pv must be (B, N, C, h, w), got {tuple(rec_pv.shape)}")
    b, n, c, h, w = rec_pv.shape
    if view_mask.shape != (b, n) or view_mask.dtype != torch.bool:
        raise ValueError(
            f"swap_reconstruction: view_mask must be ({b}, {n}) bool, got {tuple(view_mask.shape)}"
        )
    if mode in ORACLE_MODES and (true_pv is None or true_pv.shape != rec_pv.shape):
        got = None if true_pv is None else tuple(true_pv.shape)
        raise ValueError(
            f"swap_reconstruction: mode {mode!r} needs true_pv of shape {tuple(rec_pv.shape)}, got {got}"
        )
    if mode == "mean" and (mean is None or tuple(mean.shape) != (n, c, h, w)):
        got = None if mean is None else tuple(mean.shape)
        raise ValueError(f"swap_reconstruction: mode 'mean' needs mean of shape {(n, c, h, w)}, got {got}")
    if mode == "oracle_covered" and (covered is None or tuple(covered.shape) != (b, n, h, w)):
        got = None if covered is None else tuple(covered.shape)
        raise ValueError(
            f"swap_reconstruction: mode 'oracle_covered' needs covered {(b, n, h, w)}, got {got}"
        )


def swap_reconstruction(
    rec_pv: torch.Tensor,
    true_pv: torch.Tensor | None,
    view_mask: torch.Tensor,
    mode: str,
    mean: torch.Tensor | None = None,
    covered: torch.Tensor | None = None,
) -> torch.Tensor:
    """The missing slots of ``rec_pv`` replaced as ``mode`` says (module docstring); available slots kept.

    Args:
        rec_pv: (B, N, C, h, w) G-PVR's output: the available views' features, the missing slots rebuilt.
        true_pv: (B, N, C, h, w) the complete images' features (the oracle modes; else unused).
        view_mask: (B, N) bool, True = available.
        mode: one of :data:`SWAP_MODES`.
        mean: (N, C, h, w) the training mean per camera, position and channel (``mean``).
        covered: (B, N, h, w) bool, the pixels an available camera sees the ground of
            (:func:`covered_by_available`; ``oracle_covered``).

    Returns:
        (B, N, C, h, w); ``rec_pv`` itself for ``none``.
    """
    mode = check_swap_mode(mode)
    if mode == "none":
        return rec_pv
    _check_swap(rec_pv, true_pv, view_mask, mode, mean, covered)
    if mode == "mean":
        value = mean.to(rec_pv)[None].expand_as(rec_pv)
    elif mode == "oracle":
        value = true_pv.to(rec_pv)
    else:
        value = torch.where(covered.to(rec_pv.device)[:, :, None], true_pv.to(rec_pv), rec_pv)
    missing = ~view_mask.to(rec_pv.device)[:, :, None, None, None]
    return torch.where(missing, value, rec_pv)


class FeatureSwap(nn.Module):
    """A swap mode with what it needs: the training mean (``mean``) or the rig's covisibility
    (``oracle_covered``, per calibration). Holds no learned state and adds nothing to a state dict.

    Args:
        mode: one of :data:`SWAP_MODES` other than ``none``.
        rig: the model's rig (its covisibility is the default).
        feature_size: ``(h, w)`` of the PV features; stride: their stride.
        mean: (N, C, h, w) the training mean (required for ``mean``).
        max_range: metres, the farthest ground point that counts as covered.
    """

    def __init__(
        self,
        mode: str,
        rig: CameraRig,
        feature_size: tuple[int, int],
        stride: int,
        mean: torch.Tensor | None = None,
        max_range: float = 60.0,
    ) -> None:
        super().__init__()
        self.mode = check_swap_mode(mode)
        if self.mode == "none":
            raise ValueError("FeatureSwap: mode 'none' swaps nothing; use no FeatureSwap")
        n, (h, w) = len(rig), feature_size
        if self.mode == "mean" and (
            mean is None or mean.ndim != 4 or mean.shape[0] != n or mean.shape[2:] != (h, w)
        ):
            got = None if mean is None else tuple(mean.shape)
            raise ValueError(f"FeatureSwap: mode 'mean' needs a mean of shape ({n}, C, {h}, {w}), got {got}")
        self.rig, self.feature_size, self.stride, self.max_range = rig, (h, w), int(stride), float(max_range)
        self.register_buffer("mean", None if mean is None else mean.detach().float(), persistent=False)
        covis = ground_covisibility(rig, self.feature_size, self.stride, self.max_range)
        self.register_buffer("covisibility", covis, persistent=False)
        self._covis = LRUCache(8)

    @property
    def reads_truth(self) -> bool:
        """Whether the mode reads the missing views' true features from the missing slots."""
        return self.mode in ORACLE_MODES

    def covered(self, view_mask: torch.Tensor, calibration: BatchCalibration | None = None) -> torch.Tensor:
        """(B, N, h, w) bool: the pixels whose ground an available camera sees, under each sample's rig."""
        if calibration is None:
            return covered_by_available(self.covisibility, view_mask)
        own = rig_fingerprint(self.rig)
        per_sample = [
            self.covisibility
            if key == own
            else self._covis.get(
                key,
                lambda key=key: ground_covisibility(
                    calibration.rigs[key], self.feature_size, self.stride, self.max_range
                ),
            ).to(self.covisibility.device)
            for key in calibration.keys
        ]
        return covered_by_available(torch.stack(per_sample), view_mask)

    def forward(
        self,
        rec_pv: torch.Tensor,
        pv: torch.Tensor,
        view_mask: torch.Tensor,
        calibration: BatchCalibration | None = None,
    ) -> torch.Tensor:
        """G-PVR's output ``rec_pv`` (B, N, C, h, w) with the missing slots swapped; ``pv`` (B, N, C, h, w)
        the model's input features, whose missing slots hold the truth in the oracle modes."""
        covered = self.covered(view_mask, calibration) if self.mode == "oracle_covered" else None
        return swap_reconstruction(rec_pv, pv, view_mask, self.mode, self.mean, covered)

    def extra_repr(self) -> str:
        return f"mode={self.mode!r}, feature_size={self.feature_size}, stride={self.stride}"


def feature_swap_for(model: Any, mode: str, mean: torch.Tensor | None = None) -> FeatureSwap | None:
    """The :class:`FeatureSwap` of ``mode`` for a SafeMap ``model`` (None for ``none``), on its device.

    The oracle modes read the truth from the missing slots of the PV features, so the model's ``forward``
    then extracts the complete images (``abilities.reads_missing_views``).

    Args:
        model: a SafeMap (``gpvr``, ``rig``, ``pv_size``, ``pv_stride``, ``uses_previous``).
        mode: one of :data:`SWAP_MODES`.
        mean: (N, C, h, w) the training mean feature (``mean``).

    Raises:
        ValueError: an unknown mode; a model without G-PVR; an oracle mode on a model that reads a previous
            frame (its previous frame's missing views carry no truth).
    """
    mode = check_swap_mode(mode)
    if mode == "none":
        return None
    if getattr(model, "gpvr", None) is None:
        raise ValueError(f"G-PVR swap {mode!r}: the model has no G-PVR (gpvr.enabled=false)")
    if mode in ORACLE_MODES and model.uses_previous:
        raise ValueError(f"G-PVR swap {mode!r} is for single-frame models; this one reads a previous frame")
    device = next(model.parameters()).device
    return FeatureSwap(mode, model.rig, model.pv_size, model.pv_stride, mean).to(device)
