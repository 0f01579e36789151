"""The key frames an exporter writes for one SynthRoad sample: the sample itself, preceded (oldest first) by
its previous key frames when the data set is a :class:`~safemap_geo.data.synthroad.sequence.SynthRoadSequence`
(the same world seen from poses back along the lane), so an export holds consecutive frames of one map."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from safemap_geo.data.map_gt import pose_matrix_2d
from safemap_geo.data.synthroad.dataset import SynthRoad
from safemap_geo.data.synthroad.scene import Scene
from safemap_geo.data.synthroad.sequence import SynthRoadSequence, transform_scene

__all__ = ["frames_per_sample", "sample_frames"]


def frames_per_sample(ds: SynthRoad) -> int:
    """How many key frames one sample of ``ds`` is written as (1, or 1 + its previous frames)."""
    return 1 + (ds.frames if isinstance(ds, SynthRoadSequence) else 0)


def sample_frames(ds: SynthRoad, i: int) -> tuple[Scene, Iterator[tuple[np.ndarray, np.ndarray, Scene]]]:
    """``(scene, frames)`` of sample ``i``: its scene in its own ego frame (the map to write) and, oldest
    first, ``(images (N, H, W, 3) uint8, sample_T_frame (4, 4), the scene in that frame)`` per key frame; the
    last frame is the sample itself (identity pose). Frames are rendered as they are iterated."""
    images, _, _, scene = ds.render_uint8(i)
    scene = scene if scene is not None else ds.scene(i)

    def frames() -> Iterator[tuple[np.ndarray, np.ndarray, Scene]]:
        if isinstance(ds, SynthRoadSequence):
            res = ds.render_options["resolution"]
            for p in ds.previous_poses(i, scene)[::-1]:
                moved = transform_scene(scene, p, res)
                yield ds.renderer.render(moved), pose_matrix_2d(*p), moved
        yield images, np.eye(4), scene

    return scene, frames()
