"""SynthRoad: procedural multi-camera driving scenes, rendering, vectorized HD-map GT, view masks and corruptions.

Public API: :class:`SynthRoad` (torch Dataset), :func:`collate_samples`, :class:`SynthRoadDataModule`, the
helpers in :mod:`safemap_geo.data.vectors` and the corruptions in :mod:`safemap_geo.data.corruptions`.
Real data sets read from their own files: :mod:`safemap_geo.data.nuscenes`, :mod:`safemap_geo.data.argoverse2`
(shared map GT rules in :mod:`safemap_geo.data.map_gt`); SynthRoad written in their formats by
:mod:`safemap_geo.data.export` and :mod:`safemap_geo.data.export_av2`.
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
