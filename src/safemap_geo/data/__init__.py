"""SynthRoad: procedural multi-camera driving scenes, rendering, vectorized HD-map GT, view masks and corruptions.

Public API: :class:`SynthRoad` (torch Dataset), :func:`collate_samples`, :class:`SynthRoadDataModule`, the
helpers in :mod:`safemap_geo.data.vectors` and the corruptions in :mod:`safemap_geo.data.corruptions`.
"""

from safemap_geo.data.datamodule import (
    ResumableDataLoader,
    ResumableSampler,
    SynthRoadDataModule,
    collate_samples,
)
from safemap_geo.data.dataset import DEFAULT_IMAGE_SIZE, SPLITS, SynthRoad, scene_seed
from safemap_geo.data.gt import CLASSES, WINDOW

__all__ = [
    "SynthRoad",
    "SynthRoadDataModule",
    "ResumableDataLoader",
    "ResumableSampler",
    "collate_samples",
    "scene_seed",
    "SPLITS",
    "CLASSES",
    "WINDOW",
    "DEFAULT_IMAGE_SIZE",
]
