"""SynthRoad: procedural multi-camera driving scenes with exact vectorized HD-map GT.

Layers, bottom up: ``roads`` (curvature-profile roads) -> ``props`` / ``textures`` (vehicles, poles, facades,
surface noise) -> ``scene`` (one seeded scene in the ego frame) -> ``occluders`` / ``render`` (the camera
images through the rig) and ``gt`` (MapTR's extraction rules) -> ``dataset`` (frames), ``sequence``
(previous key frames along the lane) -> ``datamodule`` (Lightning).
"""

from __future__ import annotations

from safemap_geo.utils.lazy import lazy_exports

_EXPORTS = {
    "SynthRoad": "dataset",
    "SynthRoadSequence": "sequence",
    "SynthRoadDataModule": "datamodule",
    "SceneConfig": "scene",
    "generate_scene": "scene",
    "SceneRenderer": "render",
    "extract_gt": "gt",
}

__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
