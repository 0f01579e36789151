"""The map schema every layer shares, defined once: the class names of the vectorized map and the severity
levels of the corruption benchmark.

Class indices are positions in :data:`CLASSES` (0 divider, 1 ped_crossing, 2 boundary), as in MapTR. The map
window is geometry and lives with the BEV raster (:data:`safemap_geo.geometry.bev_grid.WINDOW`).
"""

from __future__ import annotations

__all__ = ["CLASSES", "SEVERITIES"]

#: map element classes, in label order (MapTR's nuScenes classes)
CLASSES: tuple[str, ...] = ("divider", "ped_crossing", "boundary")
#: MapBench's severity levels, mildest first
SEVERITIES: tuple[str, ...] = ("easy", "moderate", "hard")
