"""Real data sets read from their own on-disk formats, and SynthRoad written in those formats.

``base`` holds what every real source shares (pose and image decoding, the cached index, the data set and the
data module); ``nuscenes`` and ``argoverse2`` hold only what differs; ``lidar`` turns a key frame's LiDAR
points into depth targets; ``export_nuscenes`` and ``export_av2`` write SynthRoad as a nuScenes root or as
Argoverse 2 sensor logs (with LiDAR sweeps cast by ``export_lidar``).
"""

from __future__ import annotations

from safemap_geo.utils.lazy import lazy_exports

_EXPORTS = {
    "NuScenes": "nuscenes",
    "NuScenesDataModule": "nuscenes",
    "Argoverse2": "argoverse2",
    "Argoverse2DataModule": "argoverse2",
    "export_nuscenes": "export_nuscenes",
    "export_av2": "export_av2",
}

__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
