"""MapTRLite: a MapTR-style camera-only vectorized HD-map network sized for CPU training.

images (B, N, 3, H, W) --ResNetLite + neck--> pv (B, N, C, h, w) --pillar lifting + BEV U-Net-->
bev (B, Cb, Hb, Wb) --hierarchical-query decoder--> class logits (B, V, 3) and points (B, V, P, 2) normalised
to the map window, for every decoder layer. The three stages are separate methods (``extract_pv``,
``pv_to_bev``, ``decode``) so a subclass can work between them (SafeMap reconstructs missing views' pv).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import torch
from torch import nn

from safemap_geo.geometry import BevGrid, CameraRig
from safemap_geo.geometry.checks import check_rig_grid, check_view_mask
from safemap_geo.models.abilities import Abilities
from safemap_geo.models.backbone import PVNeck, ResNetLite
from safemap_geo.models.bev_encoder import BEVEncoder
from safemap_geo.models.calibration import BatchCalibration, LRUCache, batch_calibration
from safemap_geo.models.decoder import MapDecoder
from safemap_geo.models.dense_heads import SEG_BIAS_INIT, DenseHeads
from safemap_geo.models.one_to_many import OneToMany
from safemap_geo.models.temporal import BEVTemporalFusion, TemporalInputs, check_temporal_inputs

__all__ = [
    "MASKING_STYLES",
    "TRAINING_ONLY_PREFIXES",
    "MapTRLite",
    "PreviousFrame",
    "validate_inputs",
]

MASKING_STYLES = ("informed", "naive")
#: state-dict prefixes of the parameters only training reads (evaluation and export never do; the depth head
#: also feeds the lift with ``depth_lift``, and then starts fresh when a baseline has none)
TRAINING_ONLY_PREFIXES = ("decoder.extra_embedding.", "pv_seg_head.", "depth_head.")


class PreviousFrame(NamedTuple):
    """Frame t-1 as a model sees it: pv (B, N, C, h, w), view_mask (B, N) bool, prev_T_ego (B, 4, 4)."""

    pv: torch.Tensor
    view_mask: torch.Tensor
    prev_T_ego: torch.Tensor


_MEAN, _STD = 0.45, 0.25  # image normalisation constants (images in [0, 1])


def validate_inputs(
    images: torch.Tensor, rig: CameraRig, view_mask: torch.Tensor | None = None
) -> torch.Tensor:
    """Check a batch against the rig; return the view mask (B, N) bool on the images' device.

    Raises ValueError when ``images`` is not (B, N, 3, H, W) with ``N == len(rig)`` and ``(H, W) ==
    rig.image_size``, is not floating point, contains NaN or inf, when ``view_mask`` is not a (B, N) bool
    tensor, or when a sample has no available view.
    """
    n, (h, w) = len(rig), rig.image_size
    if not isinstance(images, torch.Tensor):
        raise ValueError(f"images must be a torch.Tensor, got {type(images).__name__}")
    if images.ndim != 5 or images.shape[1] != n or images.shape[2] != 3 or tuple(images.shape[-2:]) != (h, w):
        raise ValueError(
            f"images must be (B, N, 3, H, W) = (B, {n}, 3, {h}, {w}) for the rig {rig!r}, got "
            f"{tuple(images.shape)}"
        )
    if not images.is_floating_point():
        raise ValueError(f"images must be floating point in [0, 1], got {images.dtype}")
    # one reduction first (NaN / inf make the sum non-finite); the element-wise check, ~20x slower, only runs
    # when the sum is not finite, which finite values can also cause by overflowing
    if not bool(torch.isfinite(images.sum())) and not bool(torch.isfinite(images).all()):
        raise ValueError("images contain NaN or inf")
    return check_view_mask(view_mask, images.shape[0], n, images.device)


class MapTRLite(DenseHeads, nn.Module):
    """MapTR-style vectorized map network (docs/ARCHITECTURE.md, ``models``).

    Args:
        rig: the cameras; images must be ``(B, len(rig), 3, *rig.image_size)``.
        grid: the map window and BEV raster (Hb, Wb).
        num_classes: C (0 divider, 1 ped_crossing, 2 boundary).
        num_vec: V instance queries. num_pts: P points per instance.
        pv_channels: C of the perspective-view features.
        bev_channels: Cb of the BEV features.
        heights: pillar heights in metres for lifting (SynthRoad markings lie on z = 0).
        stack_heights: stack heights as BEV channels (True) or average them (False).
        backbone_widths, backbone_blocks: ResNetLite stages (strides 4, 8, 16, ...); no block at stride 4 by
            default (on SynthRoad it learned as fast per step as (1, 1, 1) and trains ~14 % faster).
        pv_stride: output stride of the perspective-view features (a backbone stride); image sides should be
            multiples of it so that the feature map covers the image exactly (what the lifting assumes).
        neck_levels: backbone levels fused by the neck: the output level and the coarser ones that exist
            (with the default 3 stages, 2 matters only for ``pv_stride=8``: strides 8 + 16 fused at 8).
        bev_mid_channels, bev_blocks: BEV U-Net width at full resolution and blocks at half resolution.
        d_model, num_layers, num_heads, num_points, ffn_dim, dropout: decoder.
        inter_attention: ``"mean"`` (attention between instance tokens) | ``"points"`` (MapTRv2's, per point
            index), see :class:`safemap_geo.models.decoder.DecoupledSelfAttention`.
        bev_seg: add a BEV segmentation head (output ``bev_seg``, MapTRv2's auxiliary loss).
        pv_seg: add a perspective-view segmentation head on the PV features (outputs ``pv_seg`` and
            ``pv_seg_mask``, MapTRv2's auxiliary PV loss: a training signal, which the export graph leaves
            out).
        norm: ``"bn"`` | ``"gn"`` in the CNNs.
        masking_style: how missing views are lifted: ``"informed"`` (only the available views are lifted and
            the BEV encoder sees their coverage) or ``"naive"`` (the blacked-out image goes through the CNN
            and is lifted like a real view: the BEV encoder is not told which view is missing).
        temporal_fusion: fuse the previous key frame's BEV, warped by the ego motion
            (:class:`~safemap_geo.models.temporal.BEVTemporalFusion`), when ``forward`` gets ``prev``.
        temporal_frame: which previous key frame the temporal modules read (1 = t-1, 4 = t-4 with
            ``data.sequence.frames >= 4``).
        one_to_many: hybrid one-to-many matching in training, ``{queries, k, weight}``
            (:class:`~safemap_geo.models.one_to_many.OneToMany`; None or ``queries: 0``: off). Evaluation and
            export read the one-to-one queries alone.
        depth_bins: D > 0 adds a depth head on the perspective-view features (output ``pv_depth``, logits over
            D bins of :data:`~safemap_geo.models.depth.DEPTH_RANGE`, with ``pv_depth_mask``, the (B, N) views
            to supervise); 0: none.
        depth_lift: weigh each lifted (camera, height) sample by the predicted probability of its depth
            (:class:`~safemap_geo.models.depth_lift.DepthWeightedLifter`); needs ``depth_bins > 0``.

    ``forward(images (B, N, 3, H, W) in [0, 1], view_mask (B, N) bool | None, intrinsics (B, N, 3, 3) | None,
    ego_T_cam (B, N, 4, 4) | None, prev=None) -> dict`` with ``pred_logits``
    (B, V, C), ``pred_points`` (B, V, P, 2) normalised in [0, 1] (last layer), ``aux_outputs`` (the earlier
    layers' ``{pred_logits, pred_points}``, first layer first), ``bev`` (B, Cb, Hb, Wb), ``bev_seg``
    (B, C, Hb, Wb) logits when ``bev_seg``, ``pv_seg`` (B, N, C, h, w) logits of every view's PV features and
    ``pv_seg_mask`` (B, N) bool (the views whose ``pv_seg`` has a meaning: the available ones; a missing
    view's logits are those of a zero image and its loss must be left out) when ``pv_seg``, ``aux_losses``
    ({} here), and in training with ``one_to_many``, ``one2many``: ``{"layers": [{pred_logits (B, E, C),
    pred_points (B, E, P, 2)}] first layer first, "k", "weight"}``. Views marked False are zeroed before
    the backbone and never read by the lifting (``informed``) or lifted as black images (``naive``). With
    ``intrinsics`` and ``ego_T_cam`` (for images of ``rig.image_size``) every sample is lifted with its own
    calibration (see :mod:`~safemap_geo.models.calibration`); without, with the rig's. ``prev``
    (:class:`~safemap_geo.models.temporal.TemporalInputs`) is read only with ``temporal_fusion``.
    """

    def __init__(
        self,
        rig: CameraRig,
        grid: BevGrid,
        num_classes: int = 3,
        num_vec: int = 50,
        num_pts: int = 20,
        pv_channels: int = 64,
        bev_channels: int = 128,
        heights: Sequence[float] = (-0.5, 0.0, 0.5, 1.0),
        stack_heights: bool = True,
        backbone_widths: Sequence[int] = (32, 64, 128),
        backbone_blocks: Sequence[int] = (0, 1, 1),
        pv_stride: int = 16,
        neck_levels: int = 2,
        bev_mid_channels: int = 64,
        bev_blocks: int = 1,
        d_model: int = 128,
        num_layers: int = 3,
        num_heads: int = 4,
        num_points: int = 4,
        ffn_dim: int = 256,
        dropout: float = 0.0,
        inter_attention: str = "mean",
        bev_seg: bool = False,
        pv_seg: bool = False,
        norm: str = "bn",
        masking_style: str = "informed",
        temporal_fusion: bool = False,
        temporal_frame: int = 1,
        one_to_many: Mapping[str, Any] | None = None,
        depth_bins: int = 0,
        depth_lift: bool = False,
    ) -> None:
        super().__init__()
        check_rig_grid(rig, grid)
        self.one_to_many = OneToMany.parse(one_to_many)
        if masking_style not in MASKING_STYLES:
            raise ValueError(f"masking_style must be one of {list(MASKING_STYLES)}, got {masking_style!r}")
        if (
            isinstance(temporal_frame, bool)
            or int(temporal_frame) != temporal_frame
            or int(temporal_frame) < 1
        ):
            raise ValueError(f"temporal_frame must be an integer >= 1, got {temporal_frame!r}")
        self.rig, self.grid = rig, grid
        self.masking_style = masking_style
        self.temporal_frame = int(temporal_frame)
        self.num_classes, self.num_vec, self.num_pts = num_classes, num_vec, num_pts
        self.backbone = ResNetLite(backbone_widths, backbone_blocks, norm=norm)
        self.neck = PVNeck(
            self.backbone.widths, self.backbone.strides, pv_channels, pv_stride, neck_levels, norm
        )
        self.pv_stride = pv_stride
        self.bev_encoder = BEVEncoder(
            rig, grid, pv_channels, bev_channels, heights, stack_heights, bev_mid_channels, bev_blocks, norm
        )
        self.decoder = MapDecoder(
            grid,
            num_classes,
            num_vec,
            num_pts,
            d_model,
            num_layers,
            num_heads,
            num_points,
            ffn_dim,
            bev_channels,
            dropout,
            inter_attention,
            num_extra=self.one_to_many.queries,
        )
        # a 1x1 head (MapTRv2 uses 3x3 + 1x1): the BEV U-Net already has the context, and a linear read-out
        # asks the BEV features themselves to separate the classes; cheap at 100 x 50
        self._calibrations = LRUCache(64)  # fingerprint -> CameraRig of the batches' calibrations
        self.seg_head = nn.Conv2d(bev_channels, num_classes, 1) if bev_seg else None
        if self.seg_head is not None:
            nn.init.constant_(self.seg_head.bias, SEG_BIAS_INIT)
        self.temporal = BEVTemporalFusion(grid, bev_channels) if temporal_fusion else None
        self.build_dense_heads(pv_channels, num_classes, pv_seg, depth_bins, depth_lift, norm)

    def validate(self, images: torch.Tensor, view_mask: torch.Tensor | None = None) -> torch.Tensor:
        """:func:`validate_inputs` against this model's rig; returns the (B, N) bool view mask."""
        return validate_inputs(images, self.rig, view_mask)

    def calibration(
        self, intrinsics: torch.Tensor | None, ego_T_cam: torch.Tensor | None, batch: int
    ) -> BatchCalibration | None:
        """The batch's per-sample calibration (checked against the rig), or None when none is given."""
        return batch_calibration(self.rig, intrinsics, ego_T_cam, batch, self._calibrations)

    def extract_pv(self, images: torch.Tensor, view_mask: torch.Tensor | None = None) -> torch.Tensor:
        """Perspective-view features (B, N, pv_channels, H / pv_stride, W / pv_stride) of images
        (B, N, 3, H, W).

        No input checks (see :meth:`validate`). With ``view_mask`` (B, N) bool the images of views marked
        False are zeroed first.
        """
        b, n = images.shape[:2]
        if view_mask is not None:
            images = images * view_mask.to(images.dtype)[:, :, None, None, None]
        x = (images.reshape(b * n, *images.shape[2:]) - _MEAN) / _STD
        # channels-last activations: the oneDNN convolutions run ~20 % faster on CPU
        pv = self.neck(self.backbone(x.contiguous(memory_format=torch.channels_last)))
        return pv.contiguous().reshape(b, n, *pv.shape[1:])

    def pv_to_bev(
        self,
        pv: torch.Tensor,
        view_mask: torch.Tensor | None = None,
        calibration: BatchCalibration | None = None,
    ) -> torch.Tensor:
        """BEV features (B, bev_channels, Hb, Wb) from pv (B, N, C, h, w); views marked False are not read.
        With ``depth_lift`` the samples are weighed by the depth head's distribution of the same pv."""
        if self.depth_lifter is None:
            return self.bev_encoder(pv, view_mask, calibration)
        probs = self.depth_head(pv).softmax(dim=2)
        enc = self.bev_encoder
        return enc.encode(*self.depth_lifter(enc.project_pv(pv), probs, view_mask, calibration))

    def frame_bev(
        self, pv: torch.Tensor, view_mask: torch.Tensor, calibration: BatchCalibration | None = None
    ) -> torch.Tensor:
        """Single-frame BEV (B, Cb, Hb, Wb) of pv (B, N, C, h, w) under ``masking_style``."""
        return self.pv_to_bev(pv, view_mask if self.masking_style == "informed" else None, calibration)

    @property
    def uses_previous(self) -> bool:
        """Whether the model reads the previous frame (``prev`` of ``forward``)."""
        return self.temporal is not None

    @property
    def abilities(self) -> Abilities:
        """Shared features always; the previous key frame it reads when it uses one."""
        return Abilities(
            shared_features=True, previous_frame=self.temporal_frame if self.uses_previous else 0
        )

    def previous_frame(self, prev: TemporalInputs | None, images: torch.Tensor) -> PreviousFrame | None:
        """Frame t-1's PV features (no gradient) when the model uses it and ``prev`` is given, else None."""
        if prev is None or not self.uses_previous:
            return None
        prev = check_temporal_inputs(prev, images)
        t = self._previous_index(prev.view_mask)
        mask = prev.view_mask[:, t]
        with torch.no_grad():
            pv = self.extract_pv(prev.images[:, t], mask)
        return PreviousFrame(pv, mask, prev.prev_T_ego[:, t])

    def previous_view_mask(self, prev_view_mask: torch.Tensor) -> torch.Tensor:
        """The (B, N) view mask of the previous key frame the temporal modules read, from all the previous
        frames' masks (B, T, N) (``temporal_frame``)."""
        return prev_view_mask[:, self._previous_index(prev_view_mask)]

    def _previous_index(self, prev_view_mask: torch.Tensor) -> int:
        t = self.temporal_frame - 1
        if prev_view_mask.ndim != 3 or t >= prev_view_mask.shape[1]:
            raise ValueError(
                f"temporal_frame={self.temporal_frame} but the input has "
                f"{prev_view_mask.shape[1] if prev_view_mask.ndim == 3 else 'no'} previous frames "
                "(data.sequence.frames)"
            )
        return t

    def fuse_previous(self, bev: torch.Tensor, previous: PreviousFrame | None) -> torch.Tensor:
        """BEV temporal fusion of ``bev`` with frame t-1 (identity without fusion or without a previous
        frame)."""
        if self.temporal is None or previous is None:
            return bev
        with torch.no_grad():
            prev_bev = self.frame_bev(previous.pv, previous.view_mask)
        return self.temporal(bev, prev_bev, previous.prev_T_ego)

    def decode(self, bev: torch.Tensor) -> dict:
        """The output dict (see the class docstring) from BEV features (B, Cb, Hb, Wb)."""
        layers = self.decoder(bev)
        extra = [layer.pop("one2many") for layer in layers if "one2many" in layer]
        out = {
            "pred_logits": layers[-1]["pred_logits"],
            "pred_points": layers[-1]["pred_points"],
            "aux_outputs": layers[:-1],
            "bev": bev,
            "aux_losses": {},
        }
        if extra:
            out["one2many"] = {"layers": extra, "k": self.one_to_many.k, "weight": self.one_to_many.weight}
        if self.seg_head is not None:
            out["bev_seg"] = self.seg_head(bev)
        return out

    def forward(
        self,
        images: torch.Tensor,
        view_mask: torch.Tensor | None = None,
        intrinsics: torch.Tensor | None = None,
        ego_T_cam: torch.Tensor | None = None,
        prev: TemporalInputs | None = None,
    ) -> dict:
        view_mask = self.validate(images, view_mask)
        calibration = self.calibration(intrinsics, ego_T_cam, images.shape[0])
        return self.forward_pv(
            self.extract_pv(images, view_mask), view_mask, calibration, self.previous_frame(prev, images)
        )

    def forward_pv(
        self,
        pv: torch.Tensor,
        view_mask: torch.Tensor,
        calibration: BatchCalibration | None = None,
        previous: PreviousFrame | None = None,
    ) -> dict:
        """The output dict from :meth:`extract_pv`'s features (B, N, C, h, w) and the (B, N) bool view mask
        (with the batch's :meth:`calibration` and :meth:`previous_frame`, when given).

        ``forward(images, mask) == forward_pv(extract_pv(images, mask), mask)``; an evaluation that feeds the
        same images under several view masks extracts the features once (a masked view's features are those
        of a zero image).
        """
        out = self.decode(self.fuse_previous(self.frame_bev(pv, view_mask, calibration), previous))
        return {**out, **self.dense_outputs(pv, view_mask)}

    @torch.no_grad()
    def predict_metric(self, outputs: dict) -> tuple[torch.Tensor, torch.Tensor]:
        """``(scores (B, V, C) sigmoid, points (B, V, P, 2) metres)`` of an output dict, for evaluation."""
        return outputs["pred_logits"].sigmoid(), self.grid.normalized_to_metric(outputs["pred_points"])
