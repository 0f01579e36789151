"""Differentiable camera geometry on kornia: rigs, projection, rays, BEV grids, IPM and BEV lifting.

This package imports nothing else of safemap_geo.
"""

from safemap_geo.geometry.rig import CameraRig

__all__ = ["CameraRig"]
