"""The one argument check for a camera rig and a BEV grid, shared by every function and module that takes
them."""

from __future__ import annotations

from typing import Any

from safemap_geo.geometry.bev_grid import BevGrid
from safemap_geo.geometry.rig import CameraRig

__all__ = ["check_rig_grid"]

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
