"""GT instance ids of the real-data readers, stable through the frames of a scene / log (C-mAP).

Two steps, per scene (nuScenes) or log (Argoverse 2), frames in time order:

1. :func:`source_keys`: each divider and crossing instance is keyed by the map elements it lies on, the
   smallest key of them (a divider joined from several Argoverse 2 lane-segment boundaries gets the smallest
   ``<segment id>:<side>``; merged nuScenes crossings the smallest token). Boundaries (outlines of the union
   of drivable polygons) have no map element of their own and no key.
2. :func:`link_frames`, MapTracker's rule for GT tracks (``tools/tracking/prepare_gt_tracks.py``): the
   previous frame's instances are moved into the current ego frame by the ego motion and matched to the
   current ones of the same class by the Hungarian algorithm on their overlap; a matched instance keeps its
   id. MapTracker measures the overlap as the IoU of rasterised masks (matched above 0.01); here it is the
   area shared by the instances' :data:`LINK_BUFFER_M` buffers over the smaller buffer (matched above
   :data:`LINK_MIN_OVERLAP`), and keyed instances match only instances of the same key, so two map elements
   never share an id. An instance that starts a track gets an id derived from the map: a hash of its class
   and key, for a boundary of its class and its first point in the city frame (rounded to 0.1 m); a hash
   already taken in the scene is salted with a counter.

Ids are non-negative int64 (56-bit hashes), unique within a scene.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence

import numpy as np
import shapely
from scipy.optimize import linear_sum_assignment
from shapely.geometry import LineString, Polygon

from safemap_geo.data.map_cleanup import lines_overlap
from safemap_geo.data.map_gt import NUSCENES_RULES, WINDOW, GTRules, MapGeometry, ego_layer, window_box

__all__ = ["LINK_BUFFER_M", "LINK_MIN_OVERLAP", "instance_id", "link_frames", "source_keys", "with_ids"]

LINK_BUFFER_M = 0.5
LINK_MIN_OVERLAP = 0.1
_LAYERS = {0: ("dividers", "divider_keys"), 1: ("crossings", "crossing_keys")}


def _on_crossing(instance: Polygon, element, win: Polygon) -> bool:
    """Whether a crossing instance covers most of a map crossing's part in the window."""
    part = shapely.make_valid(element).intersection(win)
    if part.is_empty or part.area <= 0:
        return False
    return instance.intersection(part).area > 0.5 * min(instance.area, part.area)


def source_keys(
    geometry: MapGeometry,
    city_T_ego: np.ndarray,
    pts: Sequence[np.ndarray],
    labels: np.ndarray,
    window=WINDOW,
    rules: GTRules = NUSCENES_RULES,
) -> list[str | None]:
    """Per GT instance (``pts`` K x (P, 2) ego-frame metres, ``labels`` (K,)), the smallest key of the map
    elements it lies on (dividers: overlapping as :func:`~safemap_geo.data.map_cleanup.lines_overlap`;
    crossings: covering most of the element); None for boundaries and where the map has no keys."""
    labels = np.asarray(labels).reshape(-1)
    if len(pts) != labels.shape[0]:
        raise ValueError(f"{len(pts)} GT polylines for {labels.shape[0]} labels")
    out: list[str | None] = [None] * len(pts)
    win = window_box(window)
    for label, (layer, key_field) in _LAYERS.items():
        keys = list(getattr(geometry, key_field))
        wanted = np.flatnonzero(labels == label)
        if not keys or wanted.size == 0:
            continue
        elements = ego_layer(geometry, city_T_ego, layer, window, rules)
        for k in wanted.tolist():
            p = np.asarray(pts[k], dtype=np.float64)
            if label == 0:
                line = LineString(p)
                hits = [keys[i] for i, g in elements if lines_overlap(line, g)]
            else:
                poly = shapely.make_valid(Polygon(p))
                hits = [keys[i] for i, g in elements if _on_crossing(poly, g, win)]
            out[k] = min(hits) if hits else None
    return out


def instance_id(label: int, key: str, used: set[int]) -> int:
    """A 56-bit id hashed from ``label`` and ``key``, salted with a counter while it is in ``used``."""
    salt = 0
    while True:
        text = f"{int(label)}|{key}" + (f"|{salt}" if salt else "")
        h = int.from_bytes(hashlib.blake2b(text.encode(), digest_size=7).digest(), "big")
        if h not in used:
            return h
        salt += 1


def _warp(pts: np.ndarray, a_T_b: np.ndarray) -> np.ndarray:
    """(P, 2) ground points of frame B in frame A."""
    return np.asarray(pts, dtype=np.float64) @ a_T_b[:2, :2].T + a_T_b[:2, 3]


def _overlap(a, b) -> float:
    """The area shared by two buffered shapes over the smaller one's area (0 when the boxes miss)."""
    ba, bb = a.bounds, b.bounds
    if ba[0] > bb[2] or bb[0] > ba[2] or ba[1] > bb[3] or bb[1] > ba[3]:
        return 0.0
    return float(a.intersection(b).area / max(min(a.area, b.area), 1e-12))


def _link(prev: dict, cur: dict, cur_T_prev: np.ndarray) -> list[tuple[int, int]]:
    """Hungarian pairs ``(i_prev, j_cur)`` of the same class and key overlapping above the threshold."""
    a = [LineString(_warp(p, cur_T_prev)).buffer(LINK_BUFFER_M) for p in prev["pts"]]
    b = [LineString(np.asarray(p, dtype=np.float64)).buffer(LINK_BUFFER_M) for p in cur["pts"]]
    score = np.zeros((len(a), len(b)))
    for i in range(len(a)):
        for j in range(len(b)):
            same = prev["labels"][i] == cur["labels"][j] and prev["keys"][i] == cur["keys"][j]
            score[i, j] = _overlap(a[i], b[j]) if same else 0.0
    if score.size == 0:
        return []
    rows, cols = linear_sum_assignment(-score)
    return [(int(i), int(j)) for i, j in zip(rows, cols) if score[i, j] > LINK_MIN_OVERLAP]


def link_frames(frames: Sequence[dict]) -> list[np.ndarray]:
    """Instance ids of the frames of one scene (module docstring).

    Args:
        frames: F dicts in time order: ``pts`` (K x (P, 2) ego-frame metres), ``labels`` (K,), ``keys`` (K,
            str or None, :func:`source_keys`) and ``city_T_ego`` (4, 4), the pose the GT was extracted at.

    Returns:
        F arrays (K_f,) int64 of ids, the same for the same map element in consecutive frames.
    """
    used: set[int] = set()
    out: list[np.ndarray] = []
    prev, prev_ids = None, None
    for f, frame in enumerate(frames):
        labels = np.asarray(frame["labels"]).reshape(-1)
        if not (len(frame["pts"]) == labels.shape[0] == len(frame["keys"])):
            raise ValueError(f"frame {f}: {len(frame['pts'])} polylines, {labels.shape[0]} labels, keys")
        T = np.asarray(frame["city_T_ego"], dtype=np.float64)
        if T.shape != (4, 4):
            raise ValueError(f"frame {f}: city_T_ego must be (4, 4), got {T.shape}")
        cur = {"pts": frame["pts"], "labels": labels, "keys": list(frame["keys"])}
        ids = np.full(labels.shape[0], -1, dtype=np.int64)
        if prev is not None:
            cur_T_prev = np.linalg.inv(T) @ prev["city_T_ego"]
            for i, j in _link(prev, cur, cur_T_prev):
                ids[j] = prev_ids[i]
        for j in np.flatnonzero(ids < 0).tolist():
            key = cur["keys"][j]
            if key is None:
                x, y = _warp(np.asarray(cur["pts"][j])[:1], T)[0]
                key = f"{x:.1f},{y:.1f}"
            ids[j] = instance_id(int(labels[j]), key, used)
            used.add(int(ids[j]))
        prev, prev_ids = {**cur, "city_T_ego": T}, ids
        out.append(ids)
    return out


def with_ids(records: list[dict]) -> list[dict]:
    """The index records of one scene (time order) with ``gt_ids`` (list of int, :func:`link_frames`) in
    place of their ``gt_keys``; each record holds ``gt_pts``, ``gt_labels``, ``gt_keys`` and
    ``city_T_ego``."""
    frames = [
        {"pts": r["gt_pts"], "labels": r["gt_labels"], "keys": r["gt_keys"], "city_T_ego": r["city_T_ego"]}
        for r in records
    ]
    ids = link_frames(frames)
    out = []
    for r, k in zip(records, ids):
        rec = {name: v for name, v in r.items() if name != "gt_keys"}
        out.append({**rec, "gt_ids": [int(v) for v in k]})
    return out
