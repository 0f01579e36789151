"""Data sources of the map learner, by source, over one shared core.

- :mod:`~safemap_geo.data.map_gt`: the class names, the map window and the vector-GT rules every source uses;
  :mod:`~safemap_geo.data.batching`: collation, the resumable training loader and the split loaders;
  :mod:`~safemap_geo.data.cache`: the on-disk sample cache.
- :mod:`~safemap_geo.data.synthroad`: SynthRoad, procedural multi-camera driving scenes (frames, sequences)
  rendered with their vectorized HD-map GT, and its data module.
- :mod:`~safemap_geo.data.real`: nuScenes and Argoverse 2 read from their own on-disk formats, and SynthRoad
  written in those formats.
- :mod:`~safemap_geo.data.corrupt`: view masks and MapBench's image corruptions.

The names below load on first use, so that a user of the data sets alone (a notebook, a loader script) does
not import Lightning, which only the data modules need.
"""

from __future__ import annotations

from safemap_geo.utils.lazy import lazy_exports

_EXPORTS = {
    "ResumableDataLoader": "batching",
    "ResumableSampler": "batching",
    "collate_samples": "batching",
    "SynthRoadDataModule": "synthroad.datamodule",
    "DEFAULT_IMAGE_SIZE": "synthroad.dataset",
    "SPLITS": "synthroad.dataset",
    "SynthRoad": "synthroad.dataset",
    "scene_seed": "synthroad.dataset",
    "SynthRoadSequence": "synthroad.sequence",
    "CLASSES": "map_gt",
    "WINDOW": "map_gt",
}

__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
