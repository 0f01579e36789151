"""The argument checks shared by every function and module that takes a camera rig, a BEV grid or a view
mask."""

from __future__ import annotations

from typing import Any

import torch

from safemap_geo.geometry.bev_grid import BevGrid
from safemap_geo.geometry.rig import CameraRig

__all__ = ["check_rig_grid", "check_view_mask"]

_NOT_GIVEN: Any = object()


def check_rig_grid(rig: Any = _NOT_GIVEN, grid: Any = _NOT_GIVEN, owner: str | None = None) -> None:
    """Check that ``rig`` is a :class:`CameraRig` and ``grid`` a :class:`BevGrid` (each only when given).

    Args:
        rig: the value passed as a rig.
        grid: the value passed as a grid.
        owner: the function or module that received them, named in the error.

    Raises:
        ValueError: ``[<owner>: ]rig must be a CameraRig, got <type>`` (or the same for the grid).
    """
    prefix = f"{owner}: " if owner else ""
    if rig is not _NOT_GIVEN and not isinstance(rig, CameraRig):
        raise ValueError(f"{prefix}rig must be a CameraRig, got {type(rig).__name__}")
    if grid is not _NOT_GIVEN and not isinstance(grid, BevGrid):
        raise ValueError(f"{prefix}grid must be a BevGrid, got {type(grid).__name__}")


def check_view_mask(
    view_mask: Any,
    batch: int,
    num_views: int,
    device: torch.device | str | None = None,
    *,
    need_view: bool = True,
) -> torch.Tensor:
    """Check a view mask and return it on ``device``: (B, N) bool, True = available; None -> all available.

    Args:
        view_mask: the value passed as a view mask, or None.
        batch: B.
        num_views: N.
        device: where the returned mask lives (default: where it is; CPU for None).
        need_view: every sample needs at least one available view.

    Raises:
        ValueError: not a bool tensor, a shape other than (B, N), or (``need_view``) a sample with no view.
    """
    if view_mask is None:
        return torch.ones(batch, num_views, dtype=torch.bool, device=device)
    if not isinstance(view_mask, torch.Tensor) or view_mask.dtype != torch.bool:
        kind = view_mask.dtype if isinstance(view_mask, torch.Tensor) else type(view_mask).__name__
        raise ValueError(
            f"view_mask must be a bool tensor of shape ({batch}, {num_views}) (True = available), got {kind}"
        )
    if tuple(view_mask.shape) != (batch, num_views):
        raise ValueError(
            f"view_mask must have shape (B, N) = ({batch}, {num_views}), got {tuple(view_mask.shape)}"
        )
    if device is not None:
        view_mask = view_mask.to(device)
    if need_view:
        empty = (~view_mask.any(1)).nonzero().flatten().tolist()
        if empty:
            raise ValueError(
                f"all views missing in sample {empty[0]}: every sample needs at least one available view "
                "(view_mask has no True entry)"
            )
    return view_mask
