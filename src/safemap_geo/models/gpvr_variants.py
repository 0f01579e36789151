"""G-PVR variants: input-dependent re-sampling in the later blocks, and temporal ray-space reconstruction.

:class:`RefinedGPVR` (``refine_sampling=True``): with ``num_blocks`` = L, block 1 refines the queries after
G-PVR's query-only deformable attention as before, and every later block first re-samples the current
panorama with a deformable attention of its own whose offsets and weights come from the updated,
input-dependent queries (the reference points stay the sampler's). Only the first attention has a cached
inference plan; the later ones cost a panorama and a ``grid_sample`` each (``benchmarks/bench_safemap.py
--gpvr num_blocks=4 refine_sampling=True``).

:class:`TemporalGPVR` (``temporal=True``): the missing camera's feature-cell rays at time t, ``K`` points on
each at depths from ``depth_range`` (geometric spacing; a ray that meets the ground is cut at the ground, so
ground rays end where they see the road), are carried by the ego motion into frame t-1 (``prev_T_ego``)
and projected through the rig into the previous frame's cameras; each point takes the available camera
of t-1 that sees it nearest to its image centre. A second deformable attention samples the previous frame's
PV features (its cameras side by side, one ``(h, N * w)`` raster) at those points, and its result is added
to the queries before the transformer blocks. With a persistent failure the missing camera is also missing
at t-1, but the ground it sees now was, a moment earlier, in view of the cameras ahead of or beside it. A
point no available camera of t-1 sees reads nothing (zero padding). The output projection of this
attention starts at zero, so a single-frame G-PVR checkpoint starts from its own reconstructions.

The image-space sampler has no temporal analogue: its reference points are panorama columns around the
seam between the missing camera's neighbours, which carry no 3D position to move by the ego motion; only a
sampler defined on rays (``ray``) can be carried into another frame.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from kornia.geometry.linalg import transform_points
from torch import nn

from safemap_geo.geometry.projection import project_points
from safemap_geo.geometry.rig import CameraRig
from safemap_geo.models.attention import DeformableAttention
from safemap_geo.models.gpvr import GPVR
from safemap_geo.models.panorama import build_panorama

__all__ = ["RefinedGPVR", "TemporalGPVR", "build_gpvr", "previous_frame_reference", "ray_points"]


def ray_points(rig: CameraRig, rays: torch.Tensor, depths: Sequence[float]) -> torch.Tensor:
    """Ego-frame points (N, Q, K, 3) at ``depths`` (K,) metres along each camera's rays (N, Q, 3) from its
    centre; points below the ground (z < 0) are moved back along the ray onto it."""
    c = rig.centres.to(rays)[:, None, None, :]  # (N, 1, 1, 3)
    r = torch.as_tensor(list(depths), dtype=rays.dtype, device=rays.device)[None, None, :]
    dz = rays[..., 2:3]
    r_ground = torch.where(dz < -1e-6, -c[..., 0, 2:3] / dz.clamp(max=-1e-6), torch.full_like(dz, math.inf))
    r = torch.minimum(r, r_ground)  # (N, Q, K)
    return c + r[..., None] * rays[:, :, None, :]


def previous_frame_reference(
    points: torch.Tensor, prev_T_ego: torch.Tensor, rig: CameraRig, available: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Where J jobs' points (J, Q, K, 3) (current ego frame) appear in the previous frame's cameras.

    Args:
        points: (J, Q, K, 3) ego-frame points at time t.
        prev_T_ego: (J, 4, 4) current ego -> previous ego frame.
        rig: the N cameras.
        available: (J, N) bool, the cameras available in the previous frame.

    Returns:
        ``(reference (J, Q, K, 2), hit (J, Q, K) bool)``: ``grid_sample`` coordinates on the previous frame's
        cameras side by side (an ``(h, N * w)`` raster, camera ``n`` in columns ``[n w, (n + 1) w)``), from
        the available camera that sees the point nearest to its image centre; points none sees get (-2, -2)
        (outside the raster).
    """
    j, q, k, _ = points.shape
    n = len(rig)
    h_img, w_img = rig.image_size
    prev = transform_points(prev_T_ego.to(points.dtype), points.reshape(j, q * k, 3))
    proj = project_points(prev, rig)  # uv (J, N, P, 2), valid (J, N, P)
    valid = proj.valid & available[:, :, None].to(proj.valid.device)
    centrality = 1.0 - (proj.uv[..., 0] / w_img - 0.5).abs() * 2.0
    score = torch.where(valid, centrality, torch.full_like(centrality, -math.inf))
    best = score.argmax(dim=1)  # (J, P)
    hit = valid.any(dim=1)
    uv = proj.uv.gather(1, best[:, None, :, None].expand(j, 1, q * k, 2))[:, 0]  # (J, P, 2)
    gx = (best.to(uv.dtype) * w_img + uv[..., 0] + 0.5) / (n * w_img) * 2.0 - 1.0
    gy = (uv[..., 1] + 0.5) / h_img * 2.0 - 1.0
    ref = torch.stack([gx, gy], dim=-1)
    ref = torch.where(hit[..., None], ref, torch.full_like(ref, -2.0))
    return ref.reshape(j, q, k, 2), hit.reshape(j, q, k)


class RefinedGPVR(GPVR):
    """G-PVR whose later blocks re-sample the panorama with offsets from the updated queries (module
    docstring).

    Args:
        refine_sampling: give every block after the first its own deformable attention (needs a sampler other
            than ``mean``).
        **kwargs: as :class:`~safemap_geo.models.gpvr.GPVR`.
    """

    def __init__(self, *args, refine_sampling: bool = True, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.refine_sampling = bool(refine_sampling) and self.sampler is not None
        heads = self.attention.num_heads if self.sampler is not None else 1
        k = self.sampler.num_points if self.sampler is not None else 1
        n_extra = max(0, len(self.blocks) - 1) if self.refine_sampling else 0
        self.block_norms = nn.ModuleList(nn.LayerNorm(self.channels) for _ in range(n_extra))
        self.block_attention = nn.ModuleList(
            DeformableAttention(self.channels, num_heads=heads, num_points=k, offset_scale=0.0)
            for _ in range(n_extra)
        )

    def refine(self, x, pv, bi, cameras, index, ref):
        panorama = build_panorama(pv[bi], index) if len(self.block_attention) else None
        for i, block in enumerate(self.blocks):
            if i >= 1 and i - 1 < len(self.block_attention):
                x = x + self.block_attention[i - 1](self.block_norms[i - 1](x), ref, panorama)
            x = block(x)
        return x


class TemporalGPVR(RefinedGPVR):
    """G-PVR that also reads the previous frame through the ego motion (module docstring).

    Args:
        depth_range: ``(near, far)`` metres of the K points on each ray (geometric spacing).
        refine_sampling: as :class:`RefinedGPVR` (default False here).
        **kwargs: as :class:`~safemap_geo.models.gpvr.GPVR` (the ``ray`` sampler is the natural companion).

    ``forward(pv, view_mask, prev=None)`` with ``prev = (prev_pv (B, N, C, h, w), prev_mask (B, N) bool,
    prev_T_ego (B, 4, 4))`` of frame t-1; without it, the single-frame G-PVR. ``last_hit_fraction`` holds the
    share of temporal points that some camera of t-1 saw in the last call (a diagnostic).
    """

    def __init__(
        self, *args, depth_range: Sequence[float] = (4.0, 40.0), refine_sampling: bool = False, **kwargs
    ) -> None:
        super().__init__(*args, refine_sampling=refine_sampling, **kwargs)
        if self.sampler is None:
            raise ValueError("TemporalGPVR: the mean sampler has no attention to extend; use sampler=ray")
        near, far = (float(v) for v in depth_range)
        if not 0 < near <= far:
            raise ValueError(f"TemporalGPVR: depth_range must be 0 < near <= far, got {depth_range!r}")
        k = self.sampler.num_points
        depths = [near * (far / near) ** (i / max(k - 1, 1)) for i in range(k)]
        self.depth_range = (near, far)
        self.register_buffer(
            "temporal_points",
            ray_points(self.rig.to(dtype=torch.float32), self.rays, depths),
            persistent=False,
        )
        self.prev_norm = nn.LayerNorm(self.channels)
        self.prev_attention = DeformableAttention(
            self.channels, num_heads=self.attention.num_heads, num_points=k, offset_scale=0.0
        )
        nn.init.zeros_(self.prev_attention.output_proj.weight)
        self._prev: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None = None
        self.last_hit_fraction: float | None = None

    def forward(self, pv, view_mask, calibration=None, prev=None):
        if prev is not None:
            prev_pv, prev_mask, prev_T_ego = prev
            if prev_pv.shape != pv.shape:
                raise ValueError(
                    f"TemporalGPVR: prev pv {tuple(prev_pv.shape)} must match pv {tuple(pv.shape)}"
                )
            if prev_mask.shape != pv.shape[:2] or prev_mask.dtype != torch.bool:
                raise ValueError(
                    f"TemporalGPVR: prev mask must be bool {tuple(pv.shape[:2])}, got "
                    f"{tuple(prev_mask.shape)}"
                )
            if tuple(prev_T_ego.shape) != (pv.shape[0], 4, 4):
                raise ValueError(
                    f"TemporalGPVR: prev_T_ego must be ({pv.shape[0]}, 4, 4), got {tuple(prev_T_ego.shape)}"
                )
        self._prev = prev
        try:
            return super().forward(pv, view_mask, calibration)
        finally:
            self._prev = None

    def refine(self, x, pv, bi, cameras, index, ref):
        if self._prev is not None:
            prev_pv, prev_mask, prev_T_ego = self._prev
            j = len(bi)
            b, n, c, h, w = prev_pv.shape
            pts = self.temporal_points[cameras].to(x.dtype)
            tref, hit = previous_frame_reference(pts, prev_T_ego[bi], self.rig, prev_mask[bi])
            self.last_hit_fraction = float(hit.float().mean())
            side = prev_pv[bi].permute(0, 2, 3, 1, 4).reshape(j, c, h, n * w)  # cameras side by side
            x = x + self.prev_attention(self.prev_norm(x), tref.to(x.dtype), side.to(x.dtype))
        return super().refine(x, pv, bi, cameras, index, ref)

    def extra_repr(self) -> str:
        return super().extra_repr() + f", temporal=True, depth_range={self.depth_range}"


def build_gpvr(
    rig: CameraRig,
    channels: int,
    feature_size: Sequence[int],
    *,
    temporal: bool = False,
    refine_sampling: bool = False,
    depth_range: Sequence[float] = (4.0, 40.0),
    **kwargs,
) -> GPVR:
    """The G-PVR of the options: :class:`TemporalGPVR` (``temporal``), :class:`RefinedGPVR`
    (``refine_sampling``) or the plain :class:`~safemap_geo.models.gpvr.GPVR`."""
    if temporal:
        return TemporalGPVR(
            rig, channels, feature_size, depth_range=depth_range, refine_sampling=refine_sampling, **kwargs
        )
    if refine_sampling:
        return RefinedGPVR(rig, channels, feature_size, refine_sampling=True, **kwargs)
    return GPVR(rig, channels, feature_size, **kwargs)
