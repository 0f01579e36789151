"""The argument checks shared by every function and module that takes a camera rig, a BEV grid, a view mask
or an image size."""

from __future__ import annotations

from typing import Any

import torch

from safemap_geo.geometry.bev_grid import BevGrid
from safemap_geo.geometry.rig import CameraRig

__all__ = ["MIN_IMAGE_SIDE", "check_image_size", "check_rig_grid", "check_view_mask"]

_NOT_GIVEN: Any = object()

#: the smallest image side a run is configured with: what the renderer and the data readers produce (the
#: model takes any size, every stride-2 stage rounding up)
MIN_IMAGE_SIDE = 8


def check_image_size(image_size: Any, key: str = "image_size") -> tuple[int, int] | None:
    """``(H, W)`` of an image size given as two whole numbers >= :data:`MIN_IMAGE_SIDE`; None stays None.

    The one rule of every configured image size (``data.image_size``, ``rig.image_size``, the data sets').

    Args:
        image_size: a sequence of two whole numbers (ints, or floats / strings holding one), or None.
        key: the name of the value, used in the error.

    Raises:
        ValueError: ``<key> must be [H, W], two whole numbers, got ...`` or ``<key> must be at least ...``.
    """
    if image_size is None:
        return None
    try:
        values = list(image_size)
        h, w = (int(v) for v in values)
        whole = not any(isinstance(v, bool) or float(v) != int(v) for v in values)
    except (TypeError, ValueError):
        whole = False
    if not whole:
        raise ValueError(f"{key} must be [H, W], two whole numbers, got {image_size!r}")
    if min(h, w) < MIN_IMAGE_SIDE:
        raise ValueError(f"{key} must be at least [{MIN_IMAGE_SIDE}, {MIN_IMAGE_SIDE}], got [{h}, {w}]")
    return h, w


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
