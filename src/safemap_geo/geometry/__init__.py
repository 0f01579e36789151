"""Differentiable camera geometry on kornia: rigs, projection, rays, BEV grids, IPM and BEV lifting.

This package imports nothing else of safemap_geo.
"""

from safemap_geo.geometry.bev_grid import BevGrid
from safemap_geo.geometry.checks import check_image_size, check_rig_grid, check_view_mask
from safemap_geo.geometry.covisibility import ground_covisibility, ground_points
from safemap_geo.geometry.ipm import ground_homography, ground_validity, ipm_warp
from safemap_geo.geometry.lift import (
    BevLifter,
    LiftPlan,
    bev_sampling_grid,
    clear_lift_cache,
    lift_to_bev,
    lift_with_grid,
    lift_with_plan,
    make_lift_plan,
)
from safemap_geo.geometry.projection import Projection, inside_image, project_camera_points, project_points
from safemap_geo.geometry.rays import (
    CameraHit,
    angles_to_directions,
    directions_to_pixels,
    pixel_rays,
    ray_angles,
)
from safemap_geo.geometry.rig import CameraRig, scale_intrinsics

__all__ = [
    "check_image_size",
    "check_rig_grid",
    "check_view_mask",
    "BevGrid",
    "BevLifter",
    "LiftPlan",
    "CameraHit",
    "CameraRig",
    "Projection",
    "angles_to_directions",
    "bev_sampling_grid",
    "clear_lift_cache",
    "directions_to_pixels",
    "ground_covisibility",
    "ground_homography",
    "ground_points",
    "ground_validity",
    "inside_image",
    "ipm_warp",
    "lift_to_bev",
    "lift_with_grid",
    "lift_with_plan",
    "make_lift_plan",
    "pixel_rays",
    "project_camera_points",
    "project_points",
    "ray_angles",
    "scale_intrinsics",
]
