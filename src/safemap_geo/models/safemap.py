"""SafeMap: MapTRLite made robust to missing cameras with G-PVR and D-BEVC (ICML 2025).

:class:`SafeMap` is a :class:`~safemap_geo.models.maptr.MapTRLite` (same parameters under the same names, so
a baseline checkpoint loads into it and the backbone learning-rate groups keep their prefixes) plus a
:class:`~safemap_geo.models.gpvr.GPVR` (``gpvr.*``) and a :class:`~safemap_geo.models.dbevc.DBEVC` loss.

``forward(images, view_mask=None, teacher_images=None)`` keeps the MapTRLite output contract
(docs/ARCHITECTURE.md):

- no view missing (``view_mask`` None or all True): exactly the MapTRLite path (no G-PVR cost); in training
  ``aux_losses`` then holds zero ``loss_rec`` / ``loss_cor``;
- views missing, G-PVR on: the student's PV features of the available views, the missing slots filled by
  G-PVR, are lifted and decoded. ``gpvr.lift`` says how the reconstruction enters the BEV
  (:mod:`~safemap_geo.models.evidence`): ``mean`` lifts every view as if observed (``pv_to_bev`` with an
  all-True mask); ``observed`` and ``gate`` keep observed and reconstructed evidence apart (the coverage input
  tells observed, reconstructed and empty cells apart, and observed views count for more where both reach a
  cell). G-PVR off: the MapTRLite path with the mask (masked mean over the available views);
- in training with views missing, the same network on the complete views is the teacher, run without
  gradient: its PV features of the missing cameras are the ``L_rec`` targets and its BEV the ``L_cor``
  target; ``aux_losses = {"loss_rec": rec_weight * L_rec, "loss_cor": dbevc.weight * L_cor}`` (already
  weighted; L_rec averaged over the reconstructed views, L_cor over the samples with a missing view).
  The teacher's passes normalise with the running statistics (batch-normalisation layers in evaluation mode
  for their duration): they change no buffer of the student and never share its batch statistics.

Complete images: the view mask says which views are missing; ``images`` are expected complete (the model
zeroes the missing views itself, as MapTRLite does), or the complete images come as ``teacher_images``.
When the teacher's images of the missing views are all black, nothing can be distilled and ``aux_losses``
are zero.

Teacher and student PV features (``shared_pv``): each view goes through the CNN on its own, so the
available views' features are the same for teacher and student and one backbone pass on the complete
images gives both (``True``: the teacher copy detached, the student copy with its missing slots replaced).
That holds only when the CNN has no batch statistics: BatchNorm layers in training mode mix the views of a
batch, through which the student would see the missing views' images. ``"auto"`` (default) shares the pass
unless a BatchNorm layer of the backbone or neck is in training mode, and otherwise runs the student on the
masked images and the teacher, without gradient, on the complete ones (``False`` always does).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from dataclasses import replace
from typing import Any

import torch
import torch.nn.functional as F

from safemap_geo.geometry import BevGrid, CameraRig
from safemap_geo.models.abilities import Abilities
from safemap_geo.models.backbone import BATCH_NORMS, frozen_norm_statistics
from safemap_geo.models.dbevc import DBEVC
from safemap_geo.models.evidence import LIFT_MODES, EvidenceLift
from safemap_geo.models.gpvr import GPVR
from safemap_geo.models.gpvr_swap import FeatureSwap, feature_swap_for
from safemap_geo.models.gpvr_variants import TemporalGPVR, build_gpvr
from safemap_geo.models.maptr import MapTRLite, PreviousFrame
from safemap_geo.utils.defaults import signature_defaults

__all__ = ["SafeMap", "dbevc_defaults", "gpvr_defaults", "pv_feature_size"]

#: SafeMap's own ``gpvr`` / ``dbevc`` options; the others are the arguments of build_gpvr / GPVR and DBEVC
_GPVR_OWN: dict[str, Any] = {"enabled": True, "rec_weight": 0.05, "lift": "mean"}
_DBEVC_OWN: dict[str, Any] = {"enabled": True}


def gpvr_defaults() -> dict[str, Any]:
    """Every ``gpvr`` option of :class:`SafeMap` with its default: ``enabled``, ``rec_weight`` (the weight of
    L_rec), ``lift`` (how the reconstruction enters the BEV, :data:`~safemap_geo.models.evidence.LIFT_MODES`)
    and the keyword arguments of :func:`~safemap_geo.models.gpvr_variants.build_gpvr` and
    :class:`~safemap_geo.models.gpvr.GPVR`, read from their signatures."""
    return {**_GPVR_OWN, **signature_defaults(build_gpvr), **signature_defaults(GPVR)}


def dbevc_defaults() -> dict[str, Any]:
    """Every ``dbevc`` option of :class:`SafeMap` with its default: ``enabled`` and the arguments of
    :class:`~safemap_geo.models.dbevc.DBEVC`, read from its signature."""
    return {**_DBEVC_OWN, **signature_defaults(DBEVC)}


def pv_feature_size(image_size: tuple[int, int], stride: int) -> tuple[int, int]:
    """``(h, w)`` of MapTRLite's PV features: every stride-2 stage maps a side ``L`` to ``ceil(L / 2)``."""
    steps = round(math.log2(int(stride)))
    if 2**steps != int(stride):
        raise ValueError(f"pv_stride must be a power of two, got {stride}")
    h, w = image_size
    for _ in range(steps):
        h, w = -(-h // 2), -(-w // 2)
    return h, w


def _options(value: Mapping[str, Any] | None, known: set[str], name: str) -> dict[str, Any]:
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        try:
            value = dict(value)  # DictConfig
        except (TypeError, ValueError):
            raise ValueError(f"SafeMap: {name} must be a mapping, got {type(value).__name__}") from None
    opts = {str(k): v for k, v in value.items()}
    unknown = set(opts) - known
    if unknown:
        raise ValueError(f"SafeMap: unknown {name} keys {sorted(unknown)}; known: {sorted(known)}")
    return opts


class SafeMap(MapTRLite):
    """MapTRLite + G-PVR + D-BEVC (module docstring).

    Args:
        rig, grid: as :class:`MapTRLite`.
        gpvr: G-PVR options, each defaulting as in :func:`gpvr_defaults`: ``enabled``, ``rec_weight`` (weight
            of L_rec), ``lift`` (``mean`` | ``observed`` | ``gate``, :mod:`~safemap_geo.models.evidence`) and
            the arguments of :func:`~safemap_geo.models.gpvr_variants.build_gpvr` and
            :class:`~safemap_geo.models.gpvr.GPVR` (``sampler``: ``image`` | ``ray`` | ``uniform`` | ``mean``;
            ``sigma`` in feature columns; ``sigma_deg`` None = half the missing hfov; ``temporal``, ...).
        dbevc: D-BEVC options, each defaulting as in :func:`dbevc_defaults`: ``enabled`` and the arguments of
            :class:`~safemap_geo.models.dbevc.DBEVC` (``distance``: ``mse`` | ``l1`` | ``kl``; ``weight``;
            ``tau``, the KL temperature).
        shared_pv: ``"auto"`` | True | False, one backbone pass for teacher and student (module docstring).
        **kwargs: every other :class:`MapTRLite` argument.
    """

    def __init__(
        self,
        rig: CameraRig,
        grid: BevGrid,
        gpvr: Mapping[str, Any] | None = None,
        dbevc: Mapping[str, Any] | None = None,
        shared_pv: bool | str = "auto",
        **kwargs: Any,
    ) -> None:
        super().__init__(rig, grid, **kwargs)
        g = {**_GPVR_OWN, **_options(gpvr, set(gpvr_defaults()), "gpvr")}
        d = {**_DBEVC_OWN, **_options(dbevc, set(dbevc_defaults()), "dbevc")}
        if shared_pv not in ("auto", True, False):
            raise ValueError(f"SafeMap: shared_pv must be 'auto', true or false, got {shared_pv!r}")
        self.shared_pv = shared_pv
        self.gpvr_enabled = bool(g.pop("enabled"))
        self.rec_weight = float(g.pop("rec_weight"))
        if not self.rec_weight >= 0:
            raise ValueError(f"SafeMap: gpvr.rec_weight must be >= 0, got {self.rec_weight}")
        lift = str(g.pop("lift"))
        if lift not in LIFT_MODES:
            raise ValueError(f"SafeMap: gpvr.lift must be one of {list(LIFT_MODES)}, got {lift!r}")
        if lift != "mean" and self.depth_lifter is not None:
            raise ValueError(f"SafeMap: gpvr.lift={lift} is not available with depth_lift (use lift=mean)")
        self.pv_size = pv_feature_size(rig.image_size, self.pv_stride)
        pv_channels = self.neck.out[0].out_channels
        self.gpvr = build_gpvr(rig, pv_channels, self.pv_size, **g) if self.gpvr_enabled else None
        use_evidence = self.gpvr is not None and lift != "mean"
        self.evidence = EvidenceLift(lift, self.bev_encoder.mid_channels) if use_evidence else None
        self.dbevc_enabled = bool(d.pop("enabled"))
        self.dbevc = DBEVC(**d)
        self.feature_swap: FeatureSwap | None = None  # set_feature_swap: evaluation only
        self._warned_black = False

    # ------------------------------------------------------------------ helpers
    def _share_pv(self) -> bool:
        if self.shared_pv != "auto":
            return bool(self.shared_pv)
        return not any(
            isinstance(m, BATCH_NORMS) and m.training
            for part in (self.backbone, self.neck)
            for m in part.modules()
        )

    def reconstruct(self, pv: torch.Tensor, view_mask: torch.Tensor, calibration=None):
        """G-PVR on ``pv`` (B, N, C, h, w) with ``view_mask`` (B, N) (and the batch's
        :meth:`calibration`): a :class:`~safemap_geo.models.gpvr.Reconstruction`."""
        if self.gpvr is None:
            raise ValueError("SafeMap.reconstruct: G-PVR is disabled (gpvr.enabled=false)")
        return self.gpvr(pv, view_mask, calibration)

    @property
    def abilities(self) -> Abilities:
        """MapTRLite's, and whether G-PVR reconstructs missing views."""
        reads = self.gpvr is not None and self.feature_swap is not None and self.feature_swap.reads_truth
        return replace(super().abilities, reconstructs_views=self.gpvr is not None, reads_missing_views=reads)

    def disable_reconstruction(self) -> None:
        """Run without G-PVR from now on: missing views are not rebuilt, the available views alone are lifted
        (the masked mean over views); raises ValueError when there is no G-PVR to switch off."""
        if self.gpvr is None:
            raise ValueError("SafeMap.disable_reconstruction: this model has no G-PVR (gpvr.enabled=false)")
        self.gpvr = None

    def set_feature_swap(self, mode: str, mean: torch.Tensor | None = None) -> None:
        """Replace G-PVR's output for the missing views at inference (``none`` | ``mean`` |
        ``oracle_covered`` | ``oracle``): :func:`~safemap_geo.models.gpvr_swap.feature_swap_for`."""
        self.feature_swap = feature_swap_for(self, mode, mean)

    def _swap(self, rec, pv: torch.Tensor, view_mask: torch.Tensor, calibration=None):
        """``rec`` with its ``pv`` swapped by :attr:`feature_swap` (unchanged without one)."""
        swap = self.feature_swap
        return rec if swap is None else rec._replace(pv=swap(rec.pv, pv, view_mask, calibration))

    @property
    def uses_previous(self) -> bool:
        return self.temporal is not None or isinstance(self.gpvr, TemporalGPVR)

    def frame_bev(self, pv: torch.Tensor, view_mask: torch.Tensor, calibration=None) -> torch.Tensor:
        if view_mask is None or bool(view_mask.all()):  # every view present: the baseline path, no G-PVR cost
            return super().frame_bev(pv, view_mask, calibration)
        return self._student(pv, view_mask, calibration)[0]

    def _student(
        self,
        pv: torch.Tensor,
        view_mask: torch.Tensor,
        calibration=None,
        previous: PreviousFrame | None = None,
    ):
        """(BEV of the incomplete views (B, Cb, Hb, Wb), Reconstruction or None); ``previous`` feeds temporal
        G-PVR."""
        if self.gpvr is None:
            if self.masking_style == "naive":  # pv holds the black images' features (see _train_forward)
                return self.pv_to_bev(pv, None, calibration), None
            pv = pv * view_mask.to(pv.dtype)[:, :, None, None, None]
            return self.pv_to_bev(pv, view_mask, calibration), None
        if isinstance(self.gpvr, TemporalGPVR) and previous is not None:
            rec = self.gpvr(pv, view_mask, calibration, prev=tuple(previous))
        else:
            rec = self.gpvr(pv, view_mask, calibration)
        rec = self._swap(rec, pv, view_mask, calibration)
        return self.lift_reconstruction(rec.pv, view_mask, calibration), rec

    def lift_reconstruction(
        self, pv: torch.Tensor, view_mask: torch.Tensor, calibration=None
    ) -> torch.Tensor:
        """BEV (B, Cb, Hb, Wb) of ``pv`` (B, N, C, h, w), whose slots marked False in ``view_mask`` (B, N)
        hold reconstructions, under ``gpvr.lift`` (:mod:`~safemap_geo.models.evidence`)."""
        if self.evidence is None:
            return self.pv_to_bev(pv, torch.ones_like(view_mask), calibration)
        enc = self.bev_encoder
        projected = enc.project_pv(pv)
        observed, observed_count = enc.lifter(projected, view_mask, calibration)
        rebuilt, rebuilt_count = enc.lifter(projected, ~view_mask, calibration)
        raster = self.evidence(observed, observed_count, rebuilt, rebuilt_count, enc.inv_heights)
        return enc.encode(raster, observed_count)

    def teacher_pv(self, images: torch.Tensor) -> torch.Tensor:
        """The complete-view teacher's PV features (B, N, C, h, w) of ``images`` (B, N, 3, H, W), without
        gradient, normalised with the running statistics: no buffer of the student changes."""
        with torch.no_grad(), frozen_norm_statistics(self):
            return self.extract_pv(images)

    def teacher_bev(self, pv: torch.Tensor, calibration=None) -> torch.Tensor:
        """The complete-view teacher's BEV (B, Cb, Hb, Wb) of every view of ``pv`` (B, N, C, h, w), as
        :meth:`teacher_pv` runs (no gradient, running statistics)."""
        with torch.no_grad(), frozen_norm_statistics(self):
            return self.pv_to_bev(pv, pv.new_ones(pv.shape[:2], dtype=torch.bool), calibration)

    def _zero_aux(self, like: torch.Tensor) -> dict[str, torch.Tensor]:
        zero = like.new_zeros(())
        return {"loss_rec": zero, "loss_cor": zero.clone()}

    # ------------------------------------------------------------------ forward
    def forward(
        self,
        images: torch.Tensor,
        view_mask: torch.Tensor | None = None,
        teacher_images: torch.Tensor | None = None,
        intrinsics: torch.Tensor | None = None,
        ego_T_cam: torch.Tensor | None = None,
        prev=None,
    ) -> dict:
        """Map predictions; see the module docstring.

        Args:
            images: (B, N, 3, H, W) in [0, 1]; views marked missing are zeroed here.
            view_mask: (B, N) bool, True = available; None = all available.
            teacher_images: (B, N, 3, H, W) complete images for the training teacher (default ``images``).
            intrinsics, ego_T_cam: (B, N, 3, 3) and (B, N, 4, 4) per-sample calibration (None: the rig's).
            prev: the previous key frames (:class:`~safemap_geo.models.temporal.TemporalInputs`), read by BEV
                temporal fusion and temporal G-PVR only; D-BEVC compares the single-frame BEVs.

        Returns:
            the MapTRLite output dict; ``aux_losses`` with ``loss_rec`` and ``loss_cor`` in training.
        """
        complete = view_mask is None or (
            isinstance(view_mask, torch.Tensor) and view_mask.dtype == torch.bool and bool(view_mask.all())
        )
        if complete:  # the baseline path, which validates the inputs itself (no second check here)
            out = super().forward(images, view_mask, intrinsics, ego_T_cam, prev=prev)
            if self.training:
                out["aux_losses"] = self._zero_aux(out["bev"])
            return out
        view_mask = self.validate(images, view_mask)
        if not self.training:
            calibration = self.calibration(intrinsics, ego_T_cam, images.shape[0])
            given = None if self.abilities.reads_missing_views else view_mask  # the oracles read the truth
            return self.forward_pv(
                self.extract_pv(images, given), view_mask, calibration, self.previous_frame(prev, images)
            )
        return self._train_forward(
            images, view_mask, teacher_images, self.calibration(intrinsics, ego_T_cam, images.shape[0]), prev
        )

    def forward_pv(
        self,
        pv: torch.Tensor,
        view_mask: torch.Tensor,
        calibration=None,
        previous: PreviousFrame | None = None,
    ) -> dict:
        """Inference from :meth:`extract_pv`'s features (see :meth:`MapTRLite.forward_pv`); G-PVR reconstructs
        the views marked False. With views missing, evaluation mode only (training needs the teacher's
        images)."""
        if self.gpvr is None or bool(view_mask.all()):
            return super().forward_pv(pv, view_mask, calibration, previous)
        if self.training:
            raise RuntimeError(
                "SafeMap.forward_pv with missing views is for evaluation mode (model.eval()); "
                "training uses forward (the teacher needs the images)"
            )
        bev, _ = self._student(pv, view_mask, calibration, previous)
        return {**self.decode(self.fuse_previous(bev, previous)), **self.dense_outputs(pv, view_mask)}

    def _train_forward(
        self,
        images: torch.Tensor,
        view_mask: torch.Tensor,
        teacher_images: torch.Tensor | None,
        calibration=None,
        prev=None,
    ) -> dict:
        complete = images
        if teacher_images is not None:
            if not isinstance(teacher_images, torch.Tensor) or teacher_images.shape != images.shape:
                shape = tuple(getattr(teacher_images, "shape", ()))
                raise ValueError(
                    f"teacher_images must have the shape of images {tuple(images.shape)}, got {shape}"
                )
            self.validate(teacher_images, None)
            complete = teacher_images
        missing = ~view_mask
        distil = bool(complete[missing].any())
        if not distil and not self._warned_black:
            warnings.warn(
                "SafeMap: the teacher's images of the missing views are black; pass complete images "
                "(the view mask says what to drop) or teacher_images to train G-PVR and D-BEVC",
                stacklevel=3,
            )
            self._warned_black = True
        need_teacher = distil and (
            (self.gpvr is not None and self.rec_weight > 0 and self.gpvr.sampler is not None)
            or self.dbevc_enabled
        )
        naive_lift = self.gpvr is None and self.masking_style == "naive"  # needs the black images' features
        if need_teacher and teacher_images is None and self._share_pv() and not naive_lift:
            pv_all = self.extract_pv(complete)
            teacher_pv = pv_all.detach()
            student_pv = pv_all  # G-PVR and the masked lifting read its available slots only
        else:
            student_pv = self.extract_pv(images, view_mask)
            teacher_pv = None
            if need_teacher:
                teacher_pv = self.teacher_pv(complete)
        previous = self.previous_frame(prev, images)
        bev, rec = self._student(student_pv, view_mask, calibration, previous)
        out = {**self.decode(self.fuse_previous(bev, previous)), **self.dense_outputs(student_pv, view_mask)}
        aux = self._zero_aux(bev)
        if teacher_pv is not None:
            if rec is not None and self.gpvr.sampler is not None and self.rec_weight > 0:
                target = teacher_pv[rec.batch, rec.camera].detach()
                aux["loss_rec"] = self.rec_weight * F.mse_loss(rec.features, target)
            if self.dbevc_enabled:
                sel = missing.any(dim=1).nonzero().flatten()
                subset = None if calibration is None else calibration.subset(sel)
                aux["loss_cor"] = self.dbevc(bev[sel], self.teacher_bev(teacher_pv[sel], subset))
        out["aux_losses"] = aux
        return out

    def extra_repr(self) -> str:
        return (
            f"gpvr_enabled={self.gpvr_enabled}, rec_weight={self.rec_weight}, "
            f"dbevc_enabled={self.dbevc_enabled}, "
            f"shared_pv={self.shared_pv!r}"
        )
