"""A depth-weighted pillar lift: each (camera, height) sample of a BEV cell weighed by the predicted
probability of that sample's depth along its ray.

A pillar point's depth in a camera is fixed by the geometry, so each visible (camera, pillar point) pair has
a precomputed depth bin (:func:`~safemap_geo.models.depth.depth_bin_index`, clamped to the end bins). The
pair's probability ``p`` is the predicted distribution (B, N, D, h, w) of its camera at its bin, read with
the same bilinear taps as its features. The weights are ``w = p / mean(p)`` over the cell's available
(camera, height) samples, and the lift is :class:`~safemap_geo.models.bev_encoder.SparseLifter`'s with each
sample's feature multiplied by its weight: in ``"mean"`` mode the p-weighted mean over the cell's samples;
with uniform probabilities every weight is 1 and the lift is the masked mean (or per-height means) exactly.
Gradients reach both the features and the probabilities.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import NamedTuple

import torch

from safemap_geo.geometry import BevGrid, CameraRig
from safemap_geo.geometry.projection import project_points
from safemap_geo.models.bev_encoder import SparseLifter, _SparseMatmul, bilinear_lift_matrix
from safemap_geo.models.calibration import BatchCalibration, LRUCache
from safemap_geo.models.depth import depth_bin_index

__all__ = ["DepthWeightedLifter", "pair_depth_bins"]


class _Taps(NamedTuple):
    """Per feature size: ``heights`` [(pairs of the height (M_z,), taps (M_z, N*h*w) CSR, transpose)],
    ``prob`` (M, N*D*h*w) CSR and transpose, ``cell`` (M,) BEV cell of every pair, ``cam`` (M,)."""

    heights: list
    prob: tuple[torch.Tensor, torch.Tensor]
    cell: torch.Tensor
    cam: torch.Tensor


def _csr(coo: torch.Tensor, device, dtype) -> tuple[torch.Tensor, torch.Tensor]:
    coo = coo.to(device=device, dtype=dtype)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "sparse CSR support is in beta"
        return coo.to_sparse_csr(), coo.t().coalesce().to_sparse_csr()


def pair_depth_bins(
    rig: CameraRig,
    grid: BevGrid,
    heights: Sequence[float],
    cam: torch.Tensor,
    target: torch.Tensor,
    bins: int,
    min_depth: float = 0.1,
) -> torch.Tensor:
    """The depth bin (M,) long of each (camera ``cam``, pillar point ``target``) pair (``target =
    z * Hb * Wb + row * Wb + col``), clamped to the end bins."""
    with torch.no_grad():
        centres = grid.cell_centres(device=rig.intrinsics.device, dtype=rig.intrinsics.dtype)  # (Hb, Wb, 2)
        hb, wb = grid.shape
        zs = centres.new_tensor([float(h) for h in heights])
        pts = torch.cat(
            [centres[None].expand(len(zs), hb, wb, 2), zs[:, None, None, None].expand(len(zs), hb, wb, 1)], -1
        ).reshape(-1, 3)
        depth = project_points(pts, rig, min_depth=min_depth).depth  # (N, Z * Hb * Wb)
    return depth_bin_index(depth[cam.to(depth.device), target.to(depth.device)], bins, clamp=True).cpu()


class DepthWeightedLifter(SparseLifter):
    """:class:`SparseLifter` whose samples are weighed by a predicted depth distribution (module docstring).

    Args:
        rig, grid: as :class:`SparseLifter`.
        bins: D, the depth bins of the distributions.
        heights, **kwargs: as :class:`SparseLifter` (``mode``, ``min_depth``, ``calibration_cache``).

    ``forward(features, probs (B, N, D, h, w), view_mask=None, calibration=None) -> (bev, coverage)`` with
    ``features`` as :class:`SparseLifter` takes them and ``probs`` summing to 1 over D (not checked).
    """

    pair_bin: torch.Tensor

    def __init__(
        self, rig: CameraRig, grid: BevGrid, bins: int, heights: Sequence[float] = (0.0,), **kwargs
    ) -> None:
        super().__init__(rig, grid, heights, **kwargs)
        self.bins = int(bins)
        pair_bin = pair_depth_bins(rig, grid, self.heights, self.cam, self.target, self.bins, self.min_depth)
        self.register_buffer("pair_bin", pair_bin, persistent=False)
        self._taps: dict[tuple, _Taps] = {}
        self._calibrated_taps = LRUCache(self.calibration_cache)

    def __getstate__(self) -> dict:
        state = super().__getstate__()
        state["_taps"] = {}
        state["_calibrated_taps"] = LRUCache(self.calibration_cache)
        return state

    def _build_taps(self, pairs, pair_bin: torch.Tensor, h: int, w: int, device, dtype) -> _Taps:
        cam, target, coords = pairs[:3]
        hw, n, m = self.shape[0] * self.shape[1], self.num_cameras, int(cam.numel())
        rows = torch.arange(m, device=cam.device)
        heights = []
        for z in range(self.num_heights):
            sel = ((target // hw) == z).nonzero().flatten()
            coo = bilinear_lift_matrix(
                cam[sel], torch.arange(sel.numel(), device=cam.device), coords[sel], sel.numel(), n, h, w
            )
            heights.append((sel.to(device), *_csr(coo, device, dtype)))
        prob = bilinear_lift_matrix(
            cam * self.bins + pair_bin.to(cam.device), rows, coords, m, n * self.bins, h, w
        )
        return _Taps(heights, _csr(prob, device, dtype), (target % hw).to(device), cam.to(device))

    def weighted_taps(self, key: str | None, rig: CameraRig | None, h: int, w: int, device, dtype):
        """``(taps, visible (N, Z * Hb * Wb))`` of the construction rig (``key`` None or its fingerprint)
        or of the calibration ``rig``, cached."""
        if key is None or key == self.rig_key:
            k = (h, w, str(device), dtype)
            if k not in self._taps:
                pairs = (self.cam, self.target, self.coords)
                self._taps[k] = self._build_taps(pairs, self.pair_bin, h, w, device, dtype)
            return self._taps[k], self.visible
        if len(rig) != self.num_cameras:
            raise ValueError(f"calibration has {len(rig)} cameras, the lifter {self.num_cameras}")
        pairs = self._calibrated_pairs.get(key, lambda: self._pairs(rig))

        def build() -> _Taps:
            bins = pair_depth_bins(
                rig, self.grid, self.heights, pairs[0], pairs[1], self.bins, self.min_depth
            )
            return self._build_taps(pairs, bins, h, w, device, dtype)

        return self._calibrated_taps.get((key, h, w, str(device), dtype), build), pairs[3].to(device=device)

    def forward(  # type: ignore[override]
        self,
        features: torch.Tensor,
        probs: torch.Tensor,
        view_mask: torch.Tensor | None = None,
        calibration: BatchCalibration | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        b, n = features.shape[:2]
        h, w = features.shape[-2:]
        if features.ndim not in (5, 6) or n != self.num_cameras:
            raise ValueError(
                f"features must be (B, {self.num_cameras}, [Z,] C, h, w), got {tuple(features.shape)}"
            )
        if tuple(probs.shape) != (b, n, self.bins, h, w):
            raise ValueError(
                f"depth probabilities must be ({b}, {n}, {self.bins}, {h}, {w}) for features "
                f"{tuple(features.shape)}, got {tuple(probs.shape)}"
            )
        out_dtype = features.dtype
        features, probs = features.float(), probs.float()
        if view_mask is None:
            mask = features.new_ones(b, n)
        else:
            mask = view_mask.to(device=features.device, dtype=features.dtype)
            features = features * mask.reshape(b, n, *([1] * (features.ndim - 2)))
        groups = [(None, list(range(b)))] if calibration is None else calibration.groups()
        if calibration is not None and len(calibration.keys) != b:
            raise ValueError(f"calibration describes {len(calibration.keys)} samples, features have {b}")
        bevs, covs, order = [], [], []
        for key, idx in groups:
            rig = None if key is None else calibration.rigs[key]
            taps, visible = self.weighted_taps(key, rig, h, w, features.device, features.dtype)
            sel = torch.tensor(idx, dtype=torch.long, device=features.device)
            one = len(groups) == 1
            bev, cov = self._weighted(
                features if one else features[sel],
                probs if one else probs[sel],
                mask if one else mask[sel],
                taps,
                visible,
            )
            bevs.append(bev)
            covs.append(cov)
            order.extend(idx)
        if len(groups) == 1:
            return bevs[0].to(out_dtype), covs[0].to(out_dtype)
        inverse = torch.argsort(torch.tensor(order, device=features.device))
        return torch.cat(bevs)[inverse].to(out_dtype), torch.cat(covs)[inverse].to(out_dtype)

    def sample_weights(self, probs: torch.Tensor, mask: torch.Tensor, taps: _Taps, count: torch.Tensor):
        """Weights (M, B) of every pair: its probability over the mean probability of its cell's available
        samples (``count`` (B, Hb * Wb) of them); 0 for unavailable views."""
        b, n, d, h, w = probs.shape
        with torch.autocast(probs.device.type, enabled=False):
            p = _SparseMatmul.apply(probs.permute(1, 2, 3, 4, 0).reshape(n * d * h * w, b), *taps.prob)
        p = p * mask.t()[taps.cam]  # (M, B)
        hw = count.shape[1]
        mean = p.new_zeros(hw, b).index_add(0, taps.cell, p) / count.t().clamp(min=1.0)
        return p / mean[taps.cell].clamp(min=1e-12)

    def _weighted(self, features, probs, mask, taps: _Taps, visible):
        z, (hb, wb) = self.num_heights, self.shape
        b, n = features.shape[:2]
        c, h, w = features.shape[-3:]
        count = (mask @ visible.to(features.dtype)).reshape(b, z, hb * wb)
        count_t = count.permute(1, 2, 0)[..., None]  # (Z, Hb*Wb, B, 1)
        weight = self.sample_weights(probs, mask, taps, count.sum(1))

        def columns(f: torch.Tensor) -> torch.Tensor:  # (B, N, C, h, w) -> (N*h*w, B*C)
            return f.permute(1, 3, 4, 0, 2).reshape(n * h * w, b * c)

        shared = columns(features) if features.ndim == 5 else None
        parts = []
        for zi, (sel, s, st) in enumerate(taps.heights):
            x = shared if shared is not None else columns(features[:, :, zi])
            with torch.autocast(x.device.type, enabled=False):
                sampled = _SparseMatmul.apply(x, s, st).reshape(-1, b, c)  # (M_z, B, C)
            weighted = sampled * weight[sel][..., None]
            part = weighted.new_zeros(hb * wb, b, c).index_add(0, taps.cell[sel], weighted)
            parts.append(part if self.mode == "mean" else part / count_t[zi].clamp(min=1.0))
        return self.combine(parts, count_t, count)

    def extra_repr(self) -> str:
        return super().extra_repr() + f", depth_bins={self.bins}"
