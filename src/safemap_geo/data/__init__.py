"""SynthRoad: procedural multi-camera driving scenes, rendering, vectorized HD-map GT, view masks and
corruptions.

Public API: :class:`SynthRoad` (torch Dataset), :func:`collate_samples`, :class:`SynthRoadDataModule`, the
helpers in :mod:`safemap_geo.data.vectors` and the corruptions in :mod:`safemap_geo.data.corruptions`.
Real data sets read from their own files: :mod:`safemap_geo.data.nuscenes`, :mod:`safemap_geo.data.argoverse2`
(shared map GT rules in :mod:`safemap_geo.data.map_gt`); SynthRoad written in their formats by
:mod:`safemap_geo.data.export` and :mod:`safemap_geo.data.export_av2`.
"""

from __future__ import annotations

from safemap_geo.utils.lazy import lazy_exports

# names load on first use, so that a user of the data sets alone (a notebook, a loader script) does not import
# Lightning, which only the data modules need
_EXPORTS = {
    "ResumableDataLoader": "datamodule",
    "ResumableSampler": "datamodule",
    "SynthRoadDataModule": "datamodule",
    "collate_samples": "datamodule",
    "DEFAULT_IMAGE_SIZE": "dataset",
    "SPLITS": "dataset",
    "SynthRoad": "dataset",
    "scene_seed": "dataset",
    "CLASSES": "gt",
    "WINDOW": "gt",
}

__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
