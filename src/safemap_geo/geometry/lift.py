"""Lifting perspective-view feature maps to the BEV raster by projecting pillar points (no learning).

Every BEV cell centre is raised to each height of ``heights`` (a pillar of ``Z`` points), projected into every
camera, and the camera's feature map is bilinearly sampled there. The BEV feature of a cell is the mean over
the (camera, height) pairs that see it; ``coverage`` counts those pairs.

Feature maps and pixels: a feature map ``(h, w)`` is taken to cover its camera's image exactly (stride
``s = W / w``, which need not be an integer), so image pixel ``u`` of a width-``W`` image maps to the
normalised ``grid_sample`` coordinate ``(u + 0.5) / W * 2 - 1`` (``align_corners=False``) whatever ``w`` is;
in feature cells that is ``(u + 0.5) * w / W - 0.5``. A network whose feature map overhangs the image
(``ceil`` padding) should crop or resize its map, or use a rig resized to ``s * (h, w)``.

Validity of a sample: camera depth ``> min_depth`` (0.1 m by default) and inside the image. Samples are read
with ``padding_mode='border'`` so the image edge is not darkened; invalid samples get weight 0.

Implementation: the cached :class:`LiftPlan` keeps only the valid samples, K slots per cell, so a lift is one
batched ``grid_sample`` of the slots plus a sum over them (:func:`lift_with_plan`; the plan and its lift are
:mod:`safemap_geo.geometry.lift_plan`, re-exported here). :func:`lift_with_grid` is the dense reference
(every camera at every cell, weighted sum).
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn

from safemap_geo.geometry.bev_grid import BevGrid
from safemap_geo.geometry.checks import check_rig_grid, check_view_mask
from safemap_geo.geometry.lift_plan import LiftPlan, lift_with_plan, make_lift_plan
from safemap_geo.geometry.projection import project_points
from safemap_geo.geometry.rig import CameraRig

__all__ = [
    "BevLifter",
    "LiftPlan",
    "bev_sampling_grid",
    "clear_lift_cache",
    "lift_to_bev",
    "lift_with_grid",
    "lift_with_plan",
    "make_lift_plan",
]


_CACHE: OrderedDict[tuple, LiftPlan] = OrderedDict()
_CACHE_SIZE = 16


def clear_lift_cache() -> None:
    """Empty the sampling-grid cache of :func:`lift_to_bev`."""
    _CACHE.clear()


def _check_heights(heights: Sequence[float]) -> tuple[float, ...]:
    try:
        hs = tuple(float(z) for z in heights)
    except (TypeError, ValueError):
        raise ValueError(f"heights must be a sequence of numbers, got {heights!r}") from None
    if len(hs) == 0:
        raise ValueError("heights must contain at least one height")
    if not all(math.isfinite(z) for z in hs):
        raise ValueError(f"heights must be finite, got {hs}")
    return hs


def bev_sampling_grid(
    rig: CameraRig,
    grid: BevGrid,
    heights: Sequence[float] = (0.0,),
    min_depth: float = 0.1,
    device: torch.device | str | None = None,
    dtype: torch.dtype | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The ``grid_sample`` locations and validity of every pillar point in every camera.

    Differentiable in the rig's calibration (computed in the rig's dtype, then cast).

    Args:
        rig: N cameras.
        grid: the BEV raster (Hb, Wb).
        heights: Z pillar heights in metres (ego z).
        min_depth: metres; points closer to (or behind) a camera plane are invalid.
        device, dtype: of the result (default: the rig's).

    Returns:
        ``(sample_grid (N, Z * Hb, Wb, 2), valid (N, Z, Hb, Wb) bool)``: ``sample_grid`` is in normalised
        ``[-1, 1]`` image coordinates (``align_corners=False``), independent of the feature size; invalid
        entries are set to -2 (outside).
    """
    check_rig_grid(rig, grid)
    hs = _check_heights(heights)
    hb, wb = grid.shape
    z = len(hs)
    work_dtype = rig.intrinsics.dtype
    centres = grid.cell_centres(device=rig.intrinsics.device, dtype=work_dtype)  # (Hb, Wb, 2)
    zs = torch.tensor(hs, device=centres.device, dtype=work_dtype)
    pts = torch.cat(
        [centres[None].expand(z, hb, wb, 2), zs[:, None, None, None].expand(z, hb, wb, 1)], dim=-1
    ).reshape(-1, 3)
    uv, _, valid = project_points(pts, rig, min_depth=min_depth)  # (N, Z*Hb*Wb, 2)
    h_img, w_img = rig.image_size
    size = uv.new_tensor([w_img, h_img])
    g = (uv + 0.5) / size * 2.0 - 1.0
    g = torch.where(valid[..., None], g, torch.full_like(g, -2.0))
    n = len(rig)
    g = g.reshape(n, z * hb, wb, 2).to(device=device, dtype=dtype)
    return g, valid.reshape(n, z, hb, wb).to(device=g.device)


def _check_features(features: torch.Tensor, n: int) -> None:
    if not isinstance(features, torch.Tensor):
        raise ValueError(f"features must be a torch.Tensor, got {type(features).__name__}")
    if features.ndim != 5:
        raise ValueError(f"features must have shape (B, N, C, h, w), got {tuple(features.shape)}")
    if features.shape[1] != n:
        raise ValueError(
            f"features have {features.shape[1]} views but the rig has {n} cameras (shape "
            f"{tuple(features.shape)})"
        )
    if not features.is_floating_point():
        raise ValueError(f"features must be floating point, got {features.dtype}")
    if not torch.isfinite(features).all():
        raise ValueError("features contain NaN or inf")


def lift_with_grid(
    features: torch.Tensor,
    sample_grid: torch.Tensor,
    valid: torch.Tensor,
    view_mask: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Lift with a precomputed grid (from :func:`bev_sampling_grid`): one batched ``grid_sample``.

    No input checks (see :func:`lift_to_bev`). Differentiable in ``features`` (and in ``sample_grid``).

    Args:
        features: (B, N, C, h, w).
        sample_grid: (N, Z * Hb, Wb, 2) normalised image coordinates.
        valid: (N, Z, Hb, Wb) bool.
        view_mask: (B, N) bool, True = available; None = all available.

    Returns:
        ``(bev (B, C, Hb, Wb), coverage (B, Hb, Wb))``, coverage in the features' dtype.
    """
    b, n, c, h, w = features.shape
    _, z, hb, wb = valid.shape
    g = sample_grid.to(dtype=features.dtype)
    g = g[None].expand(b, n, z * hb, wb, 2).reshape(b * n, z * hb, wb, 2)
    sampled = F.grid_sample(
        features.reshape(b * n, c, h, w), g, mode="bilinear", padding_mode="border", align_corners=False
    ).reshape(b, n, c, z * hb * wb)
    weight = valid.to(features.dtype).reshape(1, n, z * hb * wb)
    if view_mask is not None:
        weight = weight * view_mask.to(features.dtype)[:, :, None]
    else:
        weight = weight.expand(b, n, z * hb * wb)
    # sum over cameras of weighted samples: (B, C, Z*Hb*Wb)
    total = torch.einsum("bncp,bnp->bcp", sampled, weight).reshape(b, c, z, hb, wb).sum(dim=2)
    coverage = weight.reshape(b, n, z, hb, wb).sum(dim=(1, 2))
    bev = total / coverage.clamp(min=1.0)[:, None]
    return bev, coverage


def _cached_grid(
    rig: CameraRig,
    grid: BevGrid,
    h: int,
    w: int,
    heights: tuple[float, ...],
    min_depth: float,
    device: torch.device,
    dtype: torch.dtype,
) -> LiftPlan:
    key = (rig.fingerprint(), grid, h, w, heights, float(min_depth), str(device), dtype)
    hit = _CACHE.get(key)
    if hit is not None:
        _CACHE.move_to_end(key)
        return hit
    with torch.no_grad():
        value = make_lift_plan(*bev_sampling_grid(rig, grid, heights, min_depth, device=device, dtype=dtype))
    _CACHE[key] = value
    while len(_CACHE) > _CACHE_SIZE:
        _CACHE.popitem(last=False)
    return value


def lift_to_bev(
    features: torch.Tensor,
    rig: CameraRig,
    grid: BevGrid,
    heights: Sequence[float] = (0.0,),
    view_mask: torch.Tensor | None = None,
    min_depth: float = 0.1,
    use_cache: bool = True,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Lift per-camera feature maps to the BEV raster: masked mean over cameras and pillar heights.

    The sampling plan is cached (LRU, 16 entries) per (rig fingerprint, grid, feature size, heights,
    min_depth, device, dtype), so a steady-state call is one ``grid_sample`` of the valid samples plus a sum.
    With ``use_cache=False`` the projection is recomputed and stays differentiable in the rig's calibration;
    cached grids are constants. Always differentiable in ``features``.

    A view with ``view_mask`` False never contributes (its features are not read into the result). A sample
    whose every view is masked (an all-False row) is allowed: its coverage is 0 and its BEV is 0.

    Args:
        features: (B, N, C, h, w) feature maps, camera order of ``rig.names``, each covering its whole image.
        rig: N cameras (the image size of ``rig`` is the one the pixels refer to).
        grid: BEV raster (Hb, Wb).
        heights: Z pillar heights in metres.
        view_mask: (B, N) bool, True = available; None = all available.
        min_depth: metres, see :func:`bev_sampling_grid`.
        use_cache: reuse sampling grids across calls.

    Returns:
        ``(bev (B, C, Hb, Wb), coverage (B, Hb, Wb))``; coverage = number of (camera, height) samples used,
        in the features' dtype.
    """
    check_rig_grid(rig, grid)
    _check_features(features, len(rig))
    b, n, _, h, w = features.shape
    if view_mask is not None:
        check_view_mask(view_mask, b, n, need_view=False)
    hs = _check_heights(heights)
    if use_cache:
        plan = _cached_grid(rig, grid, h, w, hs, min_depth, features.device, features.dtype)
    else:
        plan = make_lift_plan(
            *bev_sampling_grid(
                rig.to(device=features.device),
                grid,
                hs,
                min_depth,
                device=features.device,
                dtype=features.dtype,
            )
        )
    if view_mask is not None:
        view_mask = view_mask.to(features.device)
    return lift_with_plan(features, plan, view_mask)


class BevLifter(nn.Module):
    """Module face of :func:`lift_to_bev`: the sampling plan is held in non-persistent buffers built once.

    The plan does not depend on the feature size (see the module docstring), so one set of buffers serves
    every ``(h, w)``; ``.to(device)`` / ``.double()`` move and cast it with the model, and nothing is saved in
    the ``state_dict``. Nothing is learnable.

    Args:
        rig: N cameras.
        grid: BEV raster.
        heights: Z pillar heights (m).
        min_depth: metres.
        check_inputs: validate shapes and finiteness on every call (costs one pass over the features).
    """

    points: torch.Tensor
    camera: torch.Tensor
    count: torch.Tensor
    valid: torch.Tensor

    def __init__(
        self,
        rig: CameraRig,
        grid: BevGrid,
        heights: Sequence[float] = (0.0,),
        min_depth: float = 0.1,
        check_inputs: bool = True,
    ) -> None:
        super().__init__()
        check_rig_grid(rig)
        self.rig = rig
        self.grid = grid
        self.heights = _check_heights(heights)
        self.min_depth = float(min_depth)
        self.check_inputs = check_inputs
        with torch.no_grad():
            plan = make_lift_plan(
                *bev_sampling_grid(rig, grid, self.heights, self.min_depth, dtype=torch.get_default_dtype())
            )
        for name, value in plan._asdict().items():
            self.register_buffer(name, value, persistent=False)

    @property
    def plan(self) -> LiftPlan:
        """The :class:`LiftPlan` on the module's current device and dtype."""
        return LiftPlan(self.points, self.camera, self.count, self.valid)

    def forward(
        self, features: torch.Tensor, view_mask: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Args: features (B, N, C, h, w); view_mask (B, N) bool or None. Returns (bev (B, C, Hb, Wb),
        coverage (B, Hb, Wb))."""
        if self.check_inputs:
            _check_features(features, len(self.rig))
        if view_mask is not None:
            if self.check_inputs:
                check_view_mask(view_mask, features.shape[0], features.shape[1], need_view=False)
            view_mask = view_mask.to(features.device)
        return lift_with_plan(features, self.plan, view_mask)

    def extra_repr(self) -> str:
        return f"cameras={len(self.rig)}, bev={self.grid.shape}, heights={self.heights}"
