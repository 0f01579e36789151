"""Real-data sequences (``data.sequence={frames: T}``): each sample with the ``T`` samples before it in its
scene (nuScenes) or log (Argoverse 2), as SynthRoad sequence items
(:mod:`~safemap_geo.data.synthroad.sequence`).

The index keeps a scene's samples together in time order, so a sample's previous frames are the ``T``
records before it with the same ``scene``; a sample with fewer than ``T`` earlier samples in its scene (the
first ones) is no sequence item. Items add

- ``prev_images`` (T, N, 3, H, W) float32, frame ``t-1`` first, and ``prev_view_mask`` (T, N) bool when a
  previous view failed to decode (``skip_missing``);
- ``prev_T_ego`` (T, 4, 4) float32: current-ego coordinates into each previous ego frame,
  ``inv(city_T_prev) @ city_T_cur`` of the poses the GT is extracted at;
- ``meta["prev_gt"]``: per previous frame ``{"pts", "labels", "ids"}`` in its own ego frame, and
  ``meta["gt_ids"]`` (every real item has it), the ids of :mod:`~safemap_geo.data.real.instance_ids`.

The previous frames share the current frame's calibration in a batch (``intrinsics``, ``ego_T_cam``), as
SynthRoad's do; real cameras' per-exposure ego motion makes them differ by centimetres.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

__all__ = ["check_sequence", "frame_gt", "sequence_chains", "sequence_poses"]


def check_sequence(sequence: Mapping[str, Any] | None) -> int:
    """The number of previous frames ``T`` of a ``data.sequence`` mapping (``{frames: T}``); 0 for None."""
    if sequence is None:
        return 0
    if not isinstance(sequence, Mapping):
        raise ValueError(f"data.sequence must be a mapping like {{frames: 1}} or null, got {sequence!r}")
    unknown = sorted(set(map(str, sequence)) - {"frames"})
    if unknown:
        raise ValueError(f"data.sequence: unknown keys {unknown} for real data; known: frames")
    frames = sequence.get("frames", 1)
    if isinstance(frames, bool) or not isinstance(frames, int | np.integer) or int(frames) < 1:
        raise ValueError(f"data.sequence.frames must be an integer >= 1, got {frames!r}")
    return int(frames)


def sequence_chains(samples: Sequence[Mapping[str, Any]], frames: int) -> list[tuple[int, ...]]:
    """Per item the sample indices ``(t, t-1, ..., t-T)``: the samples with ``T`` earlier samples of the same
    scene (``frames`` = T; 0: every sample alone)."""
    if frames == 0:
        return [(i,) for i in range(len(samples))]
    out = []
    for i in range(frames, len(samples)):
        chain = tuple(range(i, i - frames - 1, -1))
        if all(samples[j]["scene"] == samples[i]["scene"] for j in chain):
            out.append(chain)
    return out


def sequence_poses(current: Mapping[str, Any], previous: Sequence[Mapping[str, Any]]) -> np.ndarray:
    """(T, 4, 4) float32 ``prev_T_ego``: current-ego coordinates into each previous frame's ego frame."""
    city_T_cur = np.asarray(current["city_T_ego"], dtype=np.float64)
    out = [np.linalg.inv(np.asarray(p["city_T_ego"], dtype=np.float64)) @ city_T_cur for p in previous]
    return np.stack(out).astype(np.float32) if out else np.zeros((0, 4, 4), np.float32)


def frame_gt(record: Mapping[str, Any]) -> dict[str, Any]:
    """A record's GT with its ids: ``pts`` (K x (P, 2) float32), ``labels`` and ``ids`` (K,) int64."""
    return {
        "pts": [np.asarray(p, dtype=np.float32).reshape(-1, 2) for p in record["gt_pts"]],
        "labels": np.asarray(record["gt_labels"], dtype=np.int64).reshape(-1),
        "ids": np.asarray(record["gt_ids"], dtype=np.int64).reshape(-1),
    }
