"""G-PVR: Gaussian-based perspective-view reconstruction of missing cameras (SafeMap).

For every (sample, missing camera ``m``) the available views' PV features are laid out as a panorama
(:mod:`~safemap_geo.models.panorama`: ``m``'s two ring neighbours at the centre, the others outwards). A
learnable query map of the missing view, ``Q = h * w`` tokens of ``C`` channels plus an MLP encoding of
``m``'s viewing rays (unit ego-frame directions of its feature cells,
:func:`~safemap_geo.geometry.pixel_rays`) and a camera embedding, attends to the panorama with deformable
attention (:class:`~safemap_geo.models.attention.DeformableAttention`) whose reference points come from a
sampler (:mod:`~safemap_geo.models.samplers`: ``image``, ``ray``, ``uniform``); MAE-style pre-norm transformer
blocks refine the ``Q`` tokens, and a projection gives the reconstructed feature map (C, h, w) that takes
``m``'s slot. The ``mean`` variant (the paper's Mean-PVR baseline) fills the slot with the mean of the
available views and has no parameters.

Inference (eval mode, no autograd): the query map does not depend on the input, so its sampling plan
(locations and weights of the deformable attention) is computed once per panorama layout and cached, and only
the panorama columns that the plan reads are gathered and projected; the result is the training-mode
computation's, to float rounding (tested). The plans, the caches and when they are dropped:
:mod:`~safemap_geo.models.gpvr_plan` (:class:`GPVR` takes its caches from
:class:`~safemap_geo.models.gpvr_plan.PlanCacheMixin`).

Per-sample calibration: with a :class:`~safemap_geo.models.calibration.BatchCalibration` each
reconstruction uses its sample's rig for the panorama's ring order, the viewing rays of its queries and the
``ray`` sampler's directions; these are cached per calibration fingerprint in bounded LRUs, and a batch in
the construction rig's calibration takes the construction-time path unchanged.

Only the available slots of ``pv`` are ever read: the panorama gathers available columns and the mean masks
the missing ones, so a missing view's real features cannot leak into its reconstruction.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import torch
from torch import nn

from safemap_geo.geometry.checks import check_rig_grid, check_view_mask
from safemap_geo.geometry.rays import pixel_rays
from safemap_geo.geometry.rig import CameraRig
from safemap_geo.models.attention import DeformableAttention, MAEBlock
from safemap_geo.models.calibration import BatchCalibration, LRUCache, rig_fingerprint
from safemap_geo.models.gpvr_plan import (
    PlanCacheMixin,
    in_job_order,
    mean_of_views,
    read_pixels,
    width_groups,
)
from safemap_geo.models.panorama import PanoramaLayout, build_panorama, panorama_layout
from safemap_geo.models.samplers import SAMPLERS, build_sampler

__all__ = ["GPVR", "Reconstruction"]


class Reconstruction(NamedTuple):
    """Result of :meth:`GPVR.forward`.

    Attributes:
        pv: (B, N, C, h, w) the input with every missing slot replaced by its reconstruction.
        features: (J, C, h, w) the J reconstructions, one per missing (sample, camera) pair.
        batch: (J,) long sample index of each reconstruction.
        camera: (J,) long camera index (rig order) of each reconstruction.
    """

    pv: torch.Tensor
    features: torch.Tensor
    batch: torch.Tensor
    camera: torch.Tensor


def _check_options(
    rig: CameraRig, channels: int, feature_size: Sequence[int], sampler: str, num_heads: int, num_blocks: int
) -> tuple[int, int]:
    """The ``(h, w)`` of ``feature_size``, once the options of a :class:`GPVR` are checked."""
    check_rig_grid(rig, owner="GPVR")
    if sampler not in SAMPLERS:
        raise ValueError(f"GPVR: unknown sampler {sampler!r}; choose one of {list(SAMPLERS)}")
    try:
        h, w = (int(s) for s in feature_size)
    except (TypeError, ValueError):
        raise ValueError(f"GPVR: feature_size must be (h, w), got {feature_size!r}") from None
    if h <= 0 or w <= 0 or int(channels) <= 0:
        raise ValueError(f"GPVR: channels and feature_size must be positive, got {channels}, ({h}, {w})")
    if int(channels) % int(num_heads) != 0:
        raise ValueError(f"GPVR: channels ({channels}) must be divisible by num_heads ({num_heads})")
    if int(num_blocks) < 0:
        raise ValueError(f"GPVR: num_blocks must be >= 0, got {num_blocks}")
    if len(rig) < 2:
        raise ValueError("GPVR: a rig of one camera has nothing to reconstruct from")
    return h, w


def _check_pv(pv: torch.Tensor, cameras: int, channels: int, feature_size: tuple[int, int]) -> None:
    if not isinstance(pv, torch.Tensor) or pv.ndim != 5:
        raise ValueError(f"GPVR: pv must have shape (B, N, C, h, w), got {getattr(pv, 'shape', pv)}")
    _, n, c, h, w = pv.shape
    if n != cameras or c != channels or (h, w) != feature_size:
        raise ValueError(
            f"GPVR: pv must have shape (B, {cameras}, {channels}, {feature_size[0]}, "
            f"{feature_size[1]}), got {tuple(pv.shape)}"
        )


class GPVR(PlanCacheMixin, nn.Module):
    """Reconstruct the PV features of missing cameras from the available ones.

    Args:
        rig: the N cameras (``image_size`` = the images the feature maps cover).
        channels: C, channels of the PV feature maps.
        feature_size: ``(h, w)`` of the PV feature maps.
        sampler: ``image`` (paper), ``ray`` (3D Gaussian), ``uniform`` or ``mean`` (no attention).
        num_points: K reference points per query.
        num_heads: heads of the deformable attention and of the transformer blocks (divides C).
        num_blocks: MAE-style transformer blocks after the attention.
        mlp_ratio: hidden width of the blocks' MLPs, times C.
        sigma: ``image`` sampler's standard deviation in feature columns.
        sigma_deg: ``ray`` sampler's azimuth standard deviation in degrees (None: half the missing hfov).
        resample: redraw the reference points at every training forward (inference always uses the stored
            ones).
        dropout: dropout of the transformer blocks.
        seed: seed of the reference-point draws.
    """

    def __init__(
        self,
        rig: CameraRig,
        channels: int,
        feature_size: Sequence[int],
        sampler: str = "image",
        num_points: int = 8,
        num_heads: int = 4,
        num_blocks: int = 1,
        mlp_ratio: float = 2.0,
        sigma: float = 3.0,
        sigma_deg: float | None = None,
        resample: bool = False,
        dropout: float = 0.0,
        seed: int = 0,
    ) -> None:
        super().__init__()
        h, w = _check_options(rig, channels, feature_size, sampler, num_heads, num_blocks)
        self.rig = rig
        self.rig_key = rig_fingerprint(rig)
        self._rings = LRUCache(64)  # calibration fingerprint -> ring order of the cameras
        self._calibrated_rays = LRUCache(16)  # calibration fingerprint -> rays (N, h * w, 3)
        self.channels, self.feature_size = int(channels), (h, w)
        self.sampler_name, self.resample = sampler, bool(resample)
        self._layouts: dict[tuple, PanoramaLayout] = {}
        self._init_plan_caches()
        self.sampler = build_sampler(
            sampler, rig, h * w, num_points, sigma=sigma, sigma_deg=sigma_deg, seed=seed
        )
        if self.sampler is None:  # mean: no parameters
            self.query = None
            return
        c = self.channels
        self.query = nn.Parameter(torch.randn(h * w, c) * 0.02)
        self.register_buffer(
            "rays", pixel_rays(rig, h, w).reshape(len(rig), h * w, 3).float(), persistent=False
        )
        self.ray_encoding = nn.Sequential(nn.Linear(3, c), nn.GELU(), nn.Linear(c, c))
        self.camera_embedding = nn.Embedding(len(rig), c)
        nn.init.normal_(self.camera_embedding.weight, std=0.02)
        self.norm_query = nn.LayerNorm(c)
        # offset_scale 0: the initial sampling locations are exactly the sampler's reference points
        self.attention = DeformableAttention(c, num_heads=num_heads, num_points=num_points, offset_scale=0.0)
        self.blocks = nn.ModuleList(
            MAEBlock(c, num_heads, mlp_ratio, dropout) for _ in range(int(num_blocks))
        )
        self.norm_out = nn.LayerNorm(c)
        self.proj_out = nn.Linear(c, c)

    # ------------------------------------------------------------------ layouts
    @staticmethod
    def layout_key(missing: int, available: Sequence[int]) -> tuple[int, tuple[int, ...]]:
        """Hashable key of a panorama layout: ``(missing, sorted available indices)``."""
        return int(missing), tuple(sorted(int(a) for a in available))

    def layout(self, missing: int, available: Sequence[int], rig: CameraRig | None = None) -> PanoramaLayout:
        """The (cached) panorama layout for missing camera index ``missing`` and available indices, in the
        ring order of ``rig`` (default: the construction rig)."""
        rig = self.rig if rig is None else rig
        key = self.layout_key(missing, available)
        ring = rig.ring_order() if rig is not self.rig else None
        lay = self._layouts.get((key, ring))
        if lay is None:
            names = self.rig.names
            lay = panorama_layout(rig, names[key[0]], [names[a] for a in key[1]], self.feature_size[1])
            if len(self._layouts) > 1024:  # bounded: ring orders x mask combinations
                self._layouts.clear()
            self._layouts[(key, ring)] = lay
        return lay

    def _job_rigs(
        self, calibration: BatchCalibration | None, bi: list[int]
    ) -> list[tuple[str | None, CameraRig | None]]:
        """Per job ``(fingerprint, rig)``; ``(None, None)`` for the construction rig's calibration."""
        if calibration is None:
            return [(None, None)] * len(bi)
        out = []
        for b in bi:
            k = calibration.keys[b]
            out.append((None, None) if k == self.rig_key else (k, calibration.rigs[k]))
        return out

    def _rays(self, key: str, rig: CameraRig, device: torch.device) -> torch.Tensor:
        """Viewing rays (N, h * w, 3) of the cameras of a calibration (cached per fingerprint)."""
        h, w = self.feature_size
        rays = self._calibrated_rays.get(
            key, lambda: pixel_rays(rig, h, w).reshape(len(rig), h * w, 3).float()
        )
        return rays.to(device)

    # ------------------------------------------------------------------ forward
    def forward(
        self, pv: torch.Tensor, view_mask: torch.Tensor | None, calibration: BatchCalibration | None = None
    ) -> Reconstruction:
        """Fill the missing slots of ``pv``.

        Args:
            pv: (B, N, C, h, w) PV features; the slots marked missing are never read.
            view_mask: (B, N) bool, True = available; None = all available (nothing to do).
            calibration: each sample's rig (None: the construction rig's calibration for every sample).

        Returns:
            :class:`Reconstruction`; with no missing view ``pv`` is returned as is and ``features`` is empty.
        """
        _check_pv(pv, len(self.rig), self.channels, self.feature_size)
        b, n, c, h, w = pv.shape
        mask = check_view_mask(view_mask, b, n, pv.device)
        mask_cpu = mask.cpu()
        pairs = (~mask_cpu).nonzero(as_tuple=False).tolist()  # [(b, camera)], sample-major
        if not pairs:
            empty = pv.new_zeros(0, c, h, w)
            idx = torch.zeros(0, dtype=torch.long, device=pv.device)
            return Reconstruction(pv, empty, idx, idx)
        bi = torch.tensor([p[0] for p in pairs], dtype=torch.long, device=pv.device)
        ci = torch.tensor([p[1] for p in pairs], dtype=torch.long, device=pv.device)
        if self.sampler is None:
            feats = mean_of_views(pv, mask)[bi]
        else:
            if torch.is_grad_enabled():  # an optimiser step may follow: the cached plans may go stale
                self._plans.clear()
            if self.training and self.resample:
                self.sampler.resample()
            feats = self._attend(
                pv, mask_cpu, pairs, bi, ci, self._job_rigs(calibration, [p[0] for p in pairs])
            )
        out = pv.clone()
        out[bi, ci] = feats.to(pv.dtype)
        return Reconstruction(out, feats, bi, ci)

    def _attend(
        self,
        pv: torch.Tensor,
        mask_cpu: torch.Tensor,
        pairs: list[list[int]],
        bi: torch.Tensor,
        ci: torch.Tensor,
        rigs: list[tuple[str | None, CameraRig | None]],
    ) -> torch.Tensor:
        available = [row.nonzero().flatten().tolist() for row in mask_cpu]
        keys = [self.layout_key(cam, available[b]) for b, cam in pairs]
        layouts = [self.layout(*key, rig=rig) for key, (_, rig) in zip(keys, rigs)]
        # a job's static key: its layout and, for another calibration than the rig's, that calibration
        keys = [key if fp is None else (*key, fp) for key, (fp, _) in zip(keys, rigs)]
        groups = width_groups([lay.total_width for lay in layouts])  # batch the jobs of one panorama width
        if len(groups) == 1:  # the usual case: one panorama width, one batch
            return self._reconstruct(pv, bi, keys, layouts, ci, rigs)
        parts = []
        for js in groups:
            sel = torch.tensor(js, dtype=torch.long, device=pv.device)
            parts.append(
                self._reconstruct(
                    pv,
                    bi[sel],
                    [keys[j] for j in js],
                    [layouts[j] for j in js],
                    ci[sel],
                    [rigs[j] for j in js],
                )
            )
        return in_job_order(parts, groups)

    def _job_rays(
        self, cameras: torch.Tensor, rigs: Sequence[tuple[str | None, CameraRig | None]]
    ) -> torch.Tensor:
        """(J, Q, 3) viewing rays of the J missing cameras, each in its sample's calibration."""
        if all(fp is None for fp, _ in rigs):
            return self.rays[cameras]
        cams = cameras.tolist()
        return torch.stack(
            [
                self.rays[c] if fp is None else self._rays(fp, rig, self.rays.device)[c]
                for c, (fp, rig) in zip(cams, rigs)
            ]
        )

    def _queries(
        self, cameras: torch.Tensor, dtype: torch.dtype, rays: torch.Tensor | None = None
    ) -> torch.Tensor:
        """(J, Q, C) query maps of the J missing cameras: learnt map + ray encoding + camera embedding (in the
        parameters' dtype; ``dtype`` is that of the reference points, which autocast may keep apart)."""
        rays = self.rays[cameras] if rays is None else rays
        query = self.query[None] + self.ray_encoding(rays.to(self.query.dtype))
        return query + self.camera_embedding(cameras)[:, None, :]

    def _reconstruct(
        self,
        pv: torch.Tensor,
        bi: torch.Tensor,
        keys: Sequence[tuple],
        layouts: Sequence[PanoramaLayout],
        cameras: torch.Tensor,
        rigs: Sequence[tuple[str | None, CameraRig | None]],
    ) -> torch.Tensor:
        """Reconstructions (J, C, h, w) of J missing cameras, job j from sample ``bi[j]`` of pv (B, N, C, h,
        w), with J layouts (and their keys) of one panorama width and J calibrations."""
        h, w = self.feature_size
        static_key, index, ref = self._static_inputs(keys, layouts, pv, rigs)
        rays = self._job_rays(cameras, rigs)
        if torch.is_grad_enabled():  # recomputed every call: gradients reach the query map and its predictors
            query = self._queries(cameras, ref.dtype, rays)
            locations, weights = self.attention.sampling_plan(
                self.norm_query(query), ref, (h, index.shape[1])
            )
            x = query + self.attention.attend(build_panorama(pv[bi], index), locations, weights)
        else:
            query, job, camera, pixel, operator = self._inference_plan(static_key, cameras, ref, index, rays)
            values = read_pixels(pv, bi, job, camera, pixel)  # (P, C)
            x = query + self.attention.attend_pixels(values, operator, len(cameras))
        x = self.refine(x, pv, bi, cameras, index, ref)
        x = self.proj_out(self.norm_out(x))  # (J, Q, C)
        return x.transpose(1, 2).reshape(x.shape[0], self.channels, h, w)

    def refine(
        self,
        x: torch.Tensor,
        pv: torch.Tensor,
        bi: torch.Tensor,
        cameras: torch.Tensor,
        index: torch.Tensor,
        ref: torch.Tensor,
    ) -> torch.Tensor:
        """The transformer blocks on the attended queries x (J, Q, C) of jobs (sample ``bi``, camera
        ``cameras``) with panorama index (J, T) and reference points (J, Q, K, 2); a hook for the variants of
        :mod:`~safemap_geo.models.gpvr_variants`."""
        for block in self.blocks:
            x = block(x)
        return x

    def extra_repr(self) -> str:
        h, w = self.feature_size
        return (
            f"sampler={self.sampler_name}, channels={self.channels}, feature_size=({h}, {w}), "
            f"resample={self.resample}"
        )
