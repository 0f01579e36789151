"""Perspective-view features -> BEV features: pillar lifting (geometry core) and a small BEV U-Net.

Lifting uses the geometry core's projection (:func:`safemap_geo.geometry.bev_sampling_grid`: every BEV cell
centre raised to each pillar height, projected into every camera) and its rule: the feature of a cell is the
mean over the available cameras that see it (``view_mask`` respected, a masked view is never read into the
result). :class:`SparseLifter` computes exactly what :func:`safemap_geo.geometry.lift_to_bev` computes
(bilinear taps, border clamping, masked mean), but as one sparse matrix product over the visible
(camera, pillar point) pairs only (about one camera per point instead of all N): several times less work
than ``grid_sample`` over every camera, whose CPU backward dominates lifting otherwise. With
``stack_heights`` the heights are not averaged but stacked as channels (``Z * C``), so the BEV convolutions
can tell the ground (z = 0) from the pillar's other points.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn

from safemap_geo.geometry import BevGrid, CameraRig, bev_sampling_grid
from safemap_geo.models.backbone import BasicBlock, ConvNormAct, make_norm
from safemap_geo.models.calibration import BatchCalibration, LRUCache, rig_fingerprint

__all__ = ["BEVEncoder", "SparseLifter", "bilinear_lift_matrix"]


def bilinear_lift_matrix(
    cam: torch.Tensor,
    target: torch.Tensor,
    coords: torch.Tensor,
    num_targets: int,
    num_cameras: int,
    h: int,
    w: int,
) -> torch.Tensor:
    """Sparse COO matrix (num_targets, N * h * w) of bilinear ``grid_sample`` taps, border clamped.

    Row ``target[j]`` gets the 4 bilinear weights of pair ``j``'s location ``coords[j]`` (``grid_sample``
    coordinates, ``align_corners=False``) in the feature map of camera ``cam[j]`` (flattened ``n * h * w +
    row * w + col``); the unnormalised location is clamped to ``[0, w - 1] x [0, h - 1]`` as
    ``padding_mode="border"`` does.
    """
    col = ((coords[:, 0].double() + 1) * 0.5 * w - 0.5).clamp(0, w - 1)
    row = ((coords[:, 1].double() + 1) * 0.5 * h - 0.5).clamp(0, h - 1)
    c0, r0 = col.floor(), row.floor()
    fc, fr = col - c0, row - r0
    c0, r0 = c0.long(), r0.long()
    c1, r1 = (c0 + 1).clamp(max=w - 1), (r0 + 1).clamp(max=h - 1)
    base = cam * (h * w)
    cols = torch.cat([base + r0 * w + c0, base + r0 * w + c1, base + r1 * w + c0, base + r1 * w + c1])
    vals = torch.cat([(1 - fr) * (1 - fc), (1 - fr) * fc, fr * (1 - fc), fr * fc])
    rows = target.repeat(4)
    return torch.sparse_coo_tensor(
        torch.stack([rows, cols]), vals, (num_targets, num_cameras * h * w), check_invariants=False
    ).coalesce()


class _SparseMatmul(torch.autograd.Function):
    """``S @ x`` for a constant sparse ``S`` (CSR) with its transpose ``St`` precomputed for the backward."""

    @staticmethod
    def forward(ctx, x: torch.Tensor, s: torch.Tensor, st: torch.Tensor) -> torch.Tensor:  # type: ignore[override]
        ctx.st = st
        return s @ x

    @staticmethod
    def backward(ctx, grad: torch.Tensor):  # type: ignore[override]
        return ctx.st @ grad.contiguous(), None, None


class SparseLifter(nn.Module):
    """Lift feature maps to the BEV through the visible (camera, pillar point) pairs only (sparse products).

    Args:
        rig: N cameras (calibration fixed at construction; the buffers move with ``.to``).
        grid: BEV raster (Hb, Wb).
        heights: Z pillar heights in metres (ego z).
        mode: how the heights combine, for features ``F`` (B, N, C, h, w) or per-height features ``F_z``
            (B, N, Z, C, h, w):

            - ``"mean"``: (B, C, Hb, Wb), the mean over every available (camera, height) sample that sees the
              cell (== :func:`safemap_geo.geometry.lift_to_bev`);
            - ``"stack"``: (B, Z * C, Hb, Wb), channel ``z * C + c`` = channel c of the height-z mean over the
              cameras seeing that point;
            - ``"sum"``: (B, C, Hb, Wb), the sum over heights of the height-z means. With per-height features
              ``F_z = W_z F`` (1x1 convolutions in perspective view) this equals a 1x1 convolution
              ``sum_z W_z`` of the ``"stack"`` lift, at a fraction of the cost (lifting is linear).
        min_depth: metres (see :func:`bev_sampling_grid`).

    ``forward(features, view_mask=None, calibration=None) -> (bev, coverage (B, Hb, Wb))``, coverage = number
    of available (camera, height) samples per cell. A view marked False in ``view_mask`` (B, N) is zeroed
    before lifting, so it contributes nothing and receives no gradient. The sparse tap matrices are built on
    first use for each feature size (h, w), device and dtype, and kept (they are not part of the state dict).

    Per-sample calibration: with a :class:`~safemap_geo.models.calibration.BatchCalibration`, each sample is
    lifted with its own rig. The construction rig keeps its buffers; every other calibration's visible pairs
    and tap matrices are built on first use and kept in bounded LRUs keyed by the calibration's fingerprint
    (``calibration_cache`` entries), and a batch mixing calibrations is lifted group by group.
    """

    cam: torch.Tensor
    target: torch.Tensor
    coords: torch.Tensor
    visible: torch.Tensor

    def __init__(
        self,
        rig: CameraRig,
        grid: BevGrid,
        heights: Sequence[float] = (0.0,),
        mode: str = "mean",
        min_depth: float = 0.1,
        calibration_cache: int = 16,
    ) -> None:
        super().__init__()
        if mode not in ("mean", "stack", "sum"):
            raise ValueError(f"mode must be 'mean', 'stack' or 'sum', got {mode!r}")
        self.grid, self.heights, self.min_depth = grid, tuple(heights), float(min_depth)
        cam, target, coords, visible = self._pairs(rig)
        n = len(rig)
        z, (hb, wb) = visible.shape[1] // (grid.shape[0] * grid.shape[1]), grid.shape
        self.num_cameras, self.num_heights, self.shape, self.mode = n, z, (hb, wb), mode
        self.register_buffer("cam", cam, persistent=False)
        self.register_buffer("target", target, persistent=False)
        self.register_buffer("coords", coords, persistent=False)  # (M, 2) grid_sample coords in the camera
        self.register_buffer("visible", visible, persistent=False)  # (N, Z * Hb * Wb)
        self.rig_key = rig_fingerprint(rig)
        self._matrices: dict[tuple, list[tuple[torch.Tensor, torch.Tensor]]] = {}
        self.calibration_cache = int(calibration_cache)
        self._calibrated_pairs = LRUCache(self.calibration_cache)
        self._calibrated_matrices = LRUCache(self.calibration_cache)

    def _pairs(self, rig: CameraRig) -> tuple[torch.Tensor, ...]:
        """``(cam (M,), target (M,), coords (M, 2), visible (N, Z * Hb * Wb))`` of a rig's visible pairs."""
        with torch.no_grad():
            g, valid = bev_sampling_grid(rig, self.grid, self.heights, self.min_depth, dtype=torch.float32)
        n, z, hb, wb = valid.shape
        g, valid = g.reshape(n, z * hb * wb, 2), valid.reshape(n, z * hb * wb)
        cam, target = valid.nonzero(as_tuple=True)  # pairs, target = z * Hb*Wb + row * Wb + col
        return cam, target, g[cam, target], valid.float()

    def __getstate__(self) -> dict:
        state = dict(super().__getstate__())
        state["_matrices"] = {}  # rebuilt on demand (sparse tensors do not deep-copy or pickle everywhere)
        state["_calibrated_pairs"] = LRUCache(self.calibration_cache)
        state["_calibrated_matrices"] = LRUCache(self.calibration_cache)
        return state

    @property
    def num_pairs(self) -> int:
        """M, the number of visible (camera, pillar point) pairs."""
        return int(self.cam.numel())

    def _build_matrices(
        self, pairs: tuple[torch.Tensor, ...], h: int, w: int, device: torch.device, dtype: torch.dtype
    ) -> list[tuple[torch.Tensor, torch.Tensor]]:
        cam, target, coords = pairs[:3]
        hw = self.shape[0] * self.shape[1]
        mats = []
        for z in range(self.num_heights):
            sel = (target // hw) == z
            coo = bilinear_lift_matrix(cam[sel], target[sel] % hw, coords[sel], hw, self.num_cameras, h, w)
            coo = coo.to(device=device, dtype=dtype)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # "sparse CSR support is in beta"
                mats.append((coo.to_sparse_csr(), coo.t().coalesce().to_sparse_csr()))
        return mats

    def tap_matrices(
        self, h: int, w: int, device: torch.device, dtype: torch.dtype
    ) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """Per height, the CSR tap matrix (Hb * Wb, N * h * w) and its transpose, for features of size
        (h, w)."""
        key = (h, w, str(device), dtype)
        if key not in self._matrices:
            self._matrices[key] = self._build_matrices(
                (self.cam, self.target, self.coords), h, w, device, dtype
            )
        return self._matrices[key]

    def calibrated(self, key: str, rig: CameraRig, h: int, w: int, device: torch.device, dtype: torch.dtype):
        """``(tap matrices, visible (N, Z * Hb * Wb))`` of the calibration ``rig`` (fingerprint ``key``),
        cached."""
        if key == self.rig_key:
            return self.tap_matrices(h, w, device, dtype), self.visible
        if len(rig) != self.num_cameras:
            raise ValueError(f"calibration has {len(rig)} cameras, the lifter {self.num_cameras}")
        pairs = self._calibrated_pairs.get(key, lambda: self._pairs(rig))
        mats = self._calibrated_matrices.get(
            (key, h, w, str(device), dtype), lambda: self._build_matrices(pairs, h, w, device, dtype)
        )
        return mats, pairs[3].to(device=device)

    def forward(
        self,
        features: torch.Tensor,
        view_mask: torch.Tensor | None = None,
        calibration: BatchCalibration | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Args: features (B, N, C, h, w) or (B, N, Z, C, h, w), each map covering its whole image;
        view_mask (B, N) bool or None; calibration: each sample's rig (None: the construction rig)."""
        z = self.num_heights
        per_height = features.ndim == 6
        if (
            features.ndim not in (5, 6)
            or features.shape[1] != self.num_cameras
            or (per_height and features.shape[2] != z)
        ):
            raise ValueError(
                f"features must be (B, {self.num_cameras}, C, h, w) or (B, {self.num_cameras}, {z}, C, h, w) "
                f"for a lifter of {self.num_cameras} cameras and {z} heights, got {tuple(features.shape)}"
            )
        # sparse products in float32 for reduced-precision features (bf16-mixed autocast): CPU has no
        # bfloat16 sparse kernel, and the weighted means are better accumulated in float32 anyway
        out_dtype = features.dtype
        if out_dtype in (torch.bfloat16, torch.float16):
            features = features.float()
        bev, coverage = self._lift_calibrated(features, view_mask, calibration)
        return bev.to(out_dtype), coverage.to(out_dtype)

    def _lift_calibrated(
        self, features: torch.Tensor, view_mask: torch.Tensor | None, calibration: BatchCalibration | None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The lift of every sample with its calibration's tap matrices (grouped by calibration)."""
        b, n = features.shape[:2]
        h, w = features.shape[-2:]
        if view_mask is None:
            mask = features.new_ones(b, n)
        else:
            mask = view_mask.to(device=features.device, dtype=features.dtype)
            features = features * mask.reshape(b, n, *([1] * (features.ndim - 2)))
        if calibration is None:
            return self._lift(
                features, mask, self.tap_matrices(h, w, features.device, features.dtype), self.visible
            )
        if len(calibration.keys) != b:
            raise ValueError(f"calibration describes {len(calibration.keys)} samples, features have {b}")
        groups = calibration.groups()
        if len(groups) == 1:
            key = groups[0][0]
            return self._lift(
                features,
                mask,
                *self.calibrated(key, calibration.rigs[key], h, w, features.device, features.dtype),
            )
        bevs, covs, order = [], [], []
        for key, idx in groups:
            sel = torch.tensor(idx, dtype=torch.long, device=features.device)
            mats, visible = self.calibrated(key, calibration.rigs[key], h, w, features.device, features.dtype)
            bev, cov = self._lift(features[sel], mask[sel], mats, visible)
            bevs.append(bev)
            covs.append(cov)
            order.extend(idx)
        inverse = torch.argsort(torch.tensor(order, device=features.device))
        return torch.cat(bevs)[inverse], torch.cat(covs)[inverse]

    def _lift(self, features: torch.Tensor, mask: torch.Tensor, mats: list, visible: torch.Tensor):
        """The lift of masked features with one calibration's tap matrices and visibility."""
        z, (hb, wb) = self.num_heights, self.shape
        b, n = features.shape[:2]
        c, h, w = features.shape[-3:]
        per_height = features.ndim == 6
        count = (mask @ visible.to(features.dtype)).reshape(b, z, hb * wb)  # available samples per height
        count_t = count.permute(1, 2, 0)[..., None]  # (Z, Hb*Wb, B, 1), the layout of the products

        def columns(f: torch.Tensor) -> torch.Tensor:  # (B, N, C, h, w) -> (N*h*w, B*C)
            return f.permute(1, 3, 4, 0, 2).reshape(n * h * w, b * c)

        shared = None if per_height else columns(features)
        parts = []
        for zi, (s, st) in enumerate(mats):
            x = shared if shared is not None else columns(features[:, :, zi])
            with torch.autocast(x.device.type, enabled=False):  # autocast would cast the sparse product
                part = _SparseMatmul.apply(x, s, st).reshape(hb * wb, b, c)
            parts.append(part if self.mode == "mean" else part / count_t[zi].clamp(min=1.0))
        return self.combine(parts, count_t, count)

    def combine(self, parts: list, count_t: torch.Tensor, count: torch.Tensor):
        """``(bev, coverage)`` from the per-height lifts (Z of (Hb * Wb, B, C)), the per-height counts in the
        products' layout (Z, Hb * Wb, B, 1) and the counts (B, Z, Hb * Wb)."""
        z, (hb, wb) = self.num_heights, self.shape
        b, c = parts[0].shape[1:]
        if self.mode == "stack":
            bev = torch.stack(parts).permute(2, 0, 3, 1).reshape(b, z * c, hb, wb)
        else:
            total = torch.stack(parts).sum(0) if z > 1 else parts[0]
            if self.mode == "mean":
                total = total / count_t.sum(0).clamp(min=1.0)
            bev = total.permute(1, 2, 0).reshape(b, c, hb, wb)
        return bev.contiguous(), count.sum(1).reshape(b, hb, wb)

    def extra_repr(self) -> str:
        return (
            f"cameras={self.num_cameras}, bev={self.shape}, heights={self.num_heights}, "
            f"pairs={self.num_pairs}, mode={self.mode!r}"
        )


class BEVEncoder(nn.Module):
    """Lifting + BEV convolutions: a two-level U-Net at the grid resolution and half of it.

    Layout: 1x1 reduction of [the lifted features, coverage / Z, the normalised cell coordinates (x_n, y_n)]
    to ``mid_channels`` at (Hb, Wb), norm, ReLU -> stride-2 3x3 conv to ``out_channels`` and ``num_blocks``
    basic blocks at (Hb/2, Wb/2) -> bilinear upsampling to (Hb, Wb) + a 1x1 projection of the
    full-resolution features -> ReLU.

    With ``stack_heights`` the lifted features are the per-height means stacked (``Z * C`` channels); their
    1x1 reduction is computed exactly but cheaply by projecting in perspective view first (one ``C -> mid``
    projection per height) and summing the per-height lifts (:class:`SparseLifter` ``mode="sum"``). Without,
    it is one projection and the mean over cameras and heights.

    Args:
        rig, grid: cameras and BEV raster.
        in_channels: C of the perspective-view features.
        out_channels: Cb of the BEV features.
        heights: pillar heights (m).
        stack_heights: keep the heights apart (True) or average them (False).
        mid_channels: channels at the full resolution.
        num_blocks: basic blocks at half resolution.
        norm: ``"bn"`` | ``"gn"``.

    ``forward(pv (B, N, C, h, w), view_mask (B, N) | None, calibration | None) -> bev (B, Cb, Hb, Wb)``.
    """

    coords: torch.Tensor

    def __init__(
        self,
        rig: CameraRig,
        grid: BevGrid,
        in_channels: int = 64,
        out_channels: int = 128,
        heights: Sequence[float] = (-0.5, 0.0, 0.5, 1.0),
        stack_heights: bool = True,
        mid_channels: int = 64,
        num_blocks: int = 1,
        norm: str = "bn",
    ) -> None:
        super().__init__()
        self.grid, self.stack_heights, self.mid_channels = grid, stack_heights, mid_channels
        self.lifter = SparseLifter(rig, grid, heights, "sum" if stack_heights else "mean")
        self.num_heights = self.lifter.num_heights
        self.inv_heights = 1.0 / self.num_heights
        coords = grid.metric_to_normalized(grid.cell_centres(dtype=torch.float32)).permute(
            2, 0, 1
        )  # (2, Hb, Wb)
        self.register_buffer("coords", coords[None].contiguous(), persistent=False)
        self.project = nn.Conv2d(
            in_channels, mid_channels * (self.num_heights if stack_heights else 1), 1, bias=False
        )
        self.reduce_extra = nn.Conv2d(3, mid_channels, 1, bias=False)
        self.reduce_norm = make_norm(norm, mid_channels)
        self.down = ConvNormAct(mid_channels, out_channels, 3, 2, norm)
        self.blocks = nn.Sequential(
            *[BasicBlock(out_channels, out_channels, 1, norm) for _ in range(num_blocks)]
        )
        self.skip = ConvNormAct(mid_channels, out_channels, 1, 1, norm, act=False)
        self.out_channels = out_channels

    def project_pv(self, pv: torch.Tensor) -> torch.Tensor:
        """The 1x1 projection in perspective view, the lifter's input: (B, N, Z, mid, h, w) with
        ``stack_heights`` (one projection per height), else (B, N, mid, h, w)."""
        b, n, c, h, w = pv.shape
        x = self.project(pv.reshape(b * n, c, h, w))
        if self.stack_heights:
            return x.reshape(b, n, self.num_heights, self.mid_channels, h, w)
        return x.reshape(b, n, self.mid_channels, h, w)

    def lift(
        self,
        pv: torch.Tensor,
        view_mask: torch.Tensor | None = None,
        calibration: BatchCalibration | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The reduced lifted raster before norm and convolutions:
        ``(bev (B, mid, Hb, Wb), coverage (B, Hb, Wb))``."""
        return self.lifter(self.project_pv(pv), view_mask, calibration)

    def forward(
        self,
        pv: torch.Tensor,
        view_mask: torch.Tensor | None = None,
        calibration: BatchCalibration | None = None,
    ) -> torch.Tensor:
        return self.encode(*self.lift(pv, view_mask, calibration))

    def encode(self, bev: torch.Tensor, coverage: torch.Tensor) -> torch.Tensor:
        """BEV features (B, Cb, Hb, Wb) from the lifted raster (B, mid, Hb, Wb) and its coverage
        (B, Hb, Wb)."""
        b = bev.shape[0]
        extra = torch.cat(
            [coverage[:, None] * self.inv_heights, self.coords.expand(b, -1, -1, -1).to(bev)], 1
        )
        full = F.relu(self.reduce_norm(bev + self.reduce_extra(extra)))
        low = self.blocks(self.down(full))
        up = F.interpolate(low, size=full.shape[-2:], mode="bilinear", align_corners=False)
        return F.relu(up + self.skip(full))
