"""GT instance ids of the real-data readers on SynthRoad sequence exports: stable through consecutive frames,
distinct within a frame, and C-mAP end to end on the readers' sequence items."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from shapely.geometry import LineString

from safemap_geo.data.batching import collate_samples
from safemap_geo.data.map_gt import MapGeometry
from safemap_geo.data.real.export import export_synthroad
from safemap_geo.data.real.instance_ids import link_frames, source_keys
from safemap_geo.data.real.nuscenes import NuScenes
from safemap_geo.eval.consistency import evaluate_cmap
from safemap_geo.lit.sequence_metrics import cmap_of, has_sequence_gt, records_of

FRAMES = 2  # previous key frames per exported sample


@pytest.fixture(scope="module")
def nuscenes_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("nuscenes_seq")
    export_synthroad(
        str(root), "nuscenes", train_size=0, val_size=2, seed=4, image_size=(36, 64), sequence_frames=FRAMES
    )
    return root


@pytest.fixture(scope="module")
def av2_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("av2_seq")
    export_synthroad(
        str(root), "av2", train_size=0, val_size=1, seed=4, rig="argoverse2", image_size=(48, 64),
        sequence_frames=FRAMES,
    )  # fmt: skip
    return root


def _nuscenes(root, **kw):
    return NuScenes(root, "mini_val", version="v1.0-mini", image_size=(24, 40), **kw)


def _argoverse2(root, **kw):
    from safemap_geo.data.real.argoverse2 import Argoverse2

    return Argoverse2(root, "val", image_size=(24, 32), **kw)


def _warp(pts, a_T_b):
    p = np.asarray(pts, dtype=np.float64)
    return p @ a_T_b[:2, :2].T + a_T_b[:2, 3]


def _check_consecutive(samples):
    """Every pair of consecutive frames of one exported sample: ids unique per frame, and a shared id names
    the same map element (same class, the previous instance moved by the ego motion lies on the current)."""
    pairs = shared = 0
    for a, b in zip(samples, samples[1:]):
        ids_a, ids_b = a["gt_ids"], b["gt_ids"]
        assert len(set(ids_b)) == len(ids_b) == len(b["gt_pts"])
        step = np.linalg.norm(np.asarray(a["city_T_ego"])[:2, 3] - np.asarray(b["city_T_ego"])[:2, 3])
        if a["scene"] != b["scene"] or step > 50:
            continue  # another exported sample, 400 m away
        pairs += 1
        b_T_a = np.linalg.inv(np.asarray(b["city_T_ego"])) @ np.asarray(a["city_T_ego"])
        for j, k in enumerate(ids_b):
            if k not in ids_a:
                continue
            i = ids_a.index(k)
            assert a["gt_labels"][i] == b["gt_labels"][j]
            prev = LineString(_warp(a["gt_pts"][i], b_T_a))
            cur = LineString(np.asarray(b["gt_pts"][j]))
            assert prev.buffer(0.3).intersection(cur).length > 0.5 * min(prev.length, cur.length)
            shared += 1
        # most of the map stays in view after a few metres: most ids continue
        assert len(set(ids_a) & set(ids_b)) >= 0.6 * min(len(ids_a), len(ids_b))
    return pairs, shared


def test_nuscenes_ids_stable_through_consecutive_frames(nuscenes_root):
    ds = _nuscenes(nuscenes_root)
    pairs, shared = _check_consecutive(ds.samples)
    assert pairs == 2 * FRAMES and shared > 10
    # dividers and crossings carry their map tokens' ids; the same map gives the same ids again
    again = _nuscenes(nuscenes_root)
    assert [s["gt_ids"] for s in again.samples] == [s["gt_ids"] for s in ds.samples]


def test_av2_ids_stable_through_consecutive_frames(av2_root):
    ds = _argoverse2(av2_root)
    assert len(ds.samples) == FRAMES + 1  # the trailing sweep without images is dropped
    pairs, shared = _check_consecutive(ds.samples)
    assert pairs == FRAMES and shared > 5


def test_distinct_elements_get_distinct_ids_and_keys_follow_the_map():
    a = LineString([(-20.0, 2.0), (20.0, 2.0)])
    b = LineString([(-20.0, 2.6), (20.0, 2.6)])  # a parallel line 0.6 m away: another element
    geometry = MapGeometry([a, b], [], [], divider_keys=["k2", "k1"])
    pts = [np.asarray(a.coords), np.asarray(b.coords)]
    keys = source_keys(geometry, np.eye(4), pts, np.array([0, 0]))
    assert keys == ["k2", "k1"]
    frames = [
        {"pts": pts, "labels": np.array([0, 0]), "keys": keys, "city_T_ego": np.eye(4)},
        {"pts": pts[::-1], "labels": np.array([0, 0]), "keys": keys[::-1], "city_T_ego": np.eye(4)},
    ]
    first, second = link_frames(frames)
    assert first[0] != first[1] and list(second) == list(first[::-1])
    # without keys (boundaries) the overlap decides: the two lines, 0.6 m apart, still follow themselves
    frames = [{**f, "keys": [None, None]} for f in frames]
    first, second = link_frames(frames)
    assert first[0] != first[1] and list(second) == list(first[::-1])


def _perfect(gt):
    n = len(gt["pts"])
    return {"pts": list(gt["pts"]), "labels": np.asarray(gt["labels"]), "scores": np.ones(n)}


def _scoring():
    return SimpleNamespace(window=None, thresholds=None, metric="chamfer", cmap_score_threshold=0.4)


@pytest.mark.parametrize("reader", ["nuscenes", "av2"])
def test_cmap_end_to_end_on_real_sequence_items(reader, nuscenes_root, av2_root):
    ds = _nuscenes(nuscenes_root, sequence={"frames": 1}) if reader == "nuscenes" else None
    ds = ds or _argoverse2(av2_root, sequence={"frames": 1})
    assert len(ds) == (2 * FRAMES if reader == "nuscenes" else FRAMES)  # every frame with one before it
    batch = collate_samples([ds[i] for i in range(len(ds))])
    assert has_sequence_gt(batch) and batch["prev_images"].shape[:2] == (len(ds), 1)
    currents = [{"pts": p, "labels": np.asarray(lab)} for p, lab in zip(batch["gt_pts"], batch["gt_labels"])]
    prev_preds = [[_perfect(m["prev_gt"][0])] for m in batch["meta"]]
    records = records_of(batch, prev_preds)
    names = ("divider", "ped_crossing", "boundary")
    result = cmap_of(records, [_perfect(g) for g in currents], currents, names, _scoring())
    # the post-hoc tracker re-starts a track where a GT piece changes shape at the window edge (Chamfer
    # above 1.5 m), so perfect detections score C-mAP a little below their mAP of 1
    assert result["mAP_same_predictions"] == pytest.approx(1.0) and result["frames"] == 2 * len(ds)
    assert 0.9 < result["mAP"] <= 1.0
    # with the GT ids as track ids (a perfect tracker) C-mAP is 1
    gts, preds, seqs = [], [], []
    for k, m in enumerate(batch["meta"]):
        for g in (m["prev_gt"][0], {**currents[k], "ids": m["gt_ids"]}):
            gts.append(g)
            preds.append({**_perfect(g), "ids": np.asarray(g["ids"])})
            seqs.append(k)
    assert evaluate_cmap(preds, gts, seqs)["mAP"] == pytest.approx(1.0)


def test_swapped_track_ids_score_lower(nuscenes_root):
    ds = _nuscenes(nuscenes_root)
    frames = ds.samples[: FRAMES + 1]  # one exported sample's consecutive frames
    gts = [
        {"pts": [np.asarray(p) for p in f["gt_pts"]], "labels": np.asarray(f["gt_labels"]),
         "ids": np.asarray(f["gt_ids"])}
        for f in frames
    ]  # fmt: skip
    preds = [{**_perfect(g), "ids": g["ids"].copy()} for g in gts]
    seqs = [0] * len(gts)
    assert evaluate_cmap(preds, gts, seqs)["mAP"] == pytest.approx(1.0)
    last = preds[-1]
    shared = [j for j, k in enumerate(last["ids"]) if k in set(gts[-2]["ids"].tolist())]
    same_class = [j for j in shared if last["labels"][j] == last["labels"][shared[0]]]
    j0, j1 = same_class[:2]
    last["ids"][[j0, j1]] = last["ids"][[j1, j0]]
    assert evaluate_cmap(preds, gts, seqs)["mAP"] < 1.0
