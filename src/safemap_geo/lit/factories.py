"""Small ``_target_`` factories for Hydra configs: camera rigs and BEV grids from plain numbers."""

from __future__ import annotations

from collections.abc import Sequence

from safemap_geo.geometry.bev_grid import DEFAULT_RESOLUTION, WINDOW, BevGrid
from safemap_geo.geometry.checks import check_image_size
from safemap_geo.geometry.rig import CameraRig

__all__ = ["bev_grid", "camera_rig", "native_image_size", "nuscenes_rig"]


def camera_rig(
    preset: str = "nuscenes", image_size: Sequence[int] | None = None, cameras: Sequence[str] | None = None
) -> CameraRig:
    """A preset rig (``nuscenes`` or ``argoverse2``) at ``image_size`` (H, W), optionally a subset of
    cameras."""
    rig = CameraRig.preset(preset, check_image_size(image_size, "rig.image_size"))
    if cameras is not None:
        rig = rig.subset([str(c) for c in cameras])
    return rig


def native_image_size(preset: str = "nuscenes") -> tuple[int, int]:
    """The ``(H, W)`` of a preset rig's native camera images (nuScenes 900 x 1600): where corruptions
    apply."""
    return CameraRig.preset(preset).image_size


def nuscenes_rig(image_size: Sequence[int] | None = None) -> CameraRig:
    """The nuScenes 6-camera rig at ``image_size`` (H, W) (1600 x 900 when None)."""
    return camera_rig("nuscenes", image_size)


def bev_grid(
    x_range: Sequence[float] = WINDOW[0],
    y_range: Sequence[float] = WINDOW[1],
    resolution: float = DEFAULT_RESOLUTION,
) -> BevGrid:
    """A :class:`BevGrid` from plain lists (Hydra passes ListConfigs; the grid must stay hashable)."""
    return BevGrid(tuple(float(v) for v in x_range), tuple(float(v) for v in y_range), float(resolution))
