"""nuScenes-format round trip: SynthRoad exported as a nuScenes root, read back by the json-only loader."""

from __future__ import annotations

import json
import shutil

import cv2
import numpy as np
import pytest
import torch
from shapely.geometry import LineString

from safemap_geo.data import SynthRoad
from safemap_geo.data.map_gt import map_instances
from safemap_geo.data.real.export_nuscenes import export_nuscenes, scene_map_geometry
from safemap_geo.data.real.nuscenes import CAMERAS, NuScenes, NuScenesDataModule, official_splits, pose_matrix

SIZE = (90, 160)  # the exported JPEGs (H, W)
LOAD = (48, 80)  # what the loader returns


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    root = tmp_path_factory.mktemp("nuscenes")
    datasets = {
        "train": SynthRoad("train", 2, seed=3, image_size=SIZE),
        "val": SynthRoad("val", 3, seed=3, image_size=SIZE),
    }
    summary = export_nuscenes(root, datasets, version="v1.0-mini", seed=1)
    return root, datasets, summary


def test_official_splits_shipped():
    s = official_splits()
    assert (len(s["train"]), len(s["val"]), len(s["mini_train"]), len(s["mini_val"])) == (700, 150, 8, 2)
    assert "scene-0061" in s["mini_train"] and set(s["mini_val"]) <= set(s["val"])


def test_pose_matrix_uses_w_x_y_z():
    half = np.sqrt(0.5)
    T = pose_matrix([half, 0.0, 0.0, half], [1.0, 2.0, 0.0])  # 90 degrees about z
    np.testing.assert_allclose(T[:3, :3] @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(T[:3, 3], [1, 2, 0])


def test_export_layout(exported):
    root, _, summary = exported
    assert summary["scenes"] == {"train": ["scene-0061", "scene-0553"], "val": ["scene-0103", "scene-0916"]}
    for name in (
        "scene",
        "sample",
        "sample_data",
        "calibrated_sensor",
        "ego_pose",
        "sensor",
        "log",
        "map",
        "category",
        "sample_annotation",
    ):
        assert isinstance(json.loads((root / "v1.0-mini" / f"{name}.json").read_text()), list)
    expansion = json.loads((root / "maps" / "expansion" / "synthroad.json").read_text())
    assert expansion["version"] == "1.3" and expansion["road_segment"] and expansion["lane_divider"]
    sd = json.loads((root / "v1.0-mini" / "sample_data.json").read_text())
    assert len(sd) == 5 * 7 and all((root / r["filename"]).is_file() for r in sd)  # 6 cameras + LIDAR_TOP
    lidar = [r for r in sd if r["fileformat"] == "pcd"]
    assert len(lidar) == 5 and all(r["filename"].startswith("samples/LIDAR_TOP/") for r in lidar)


def _chamfer(a: np.ndarray, b: np.ndarray) -> float:
    la, lb = LineString(a), LineString(b)
    pa = np.array([la.interpolate(t, normalized=True).coords[0] for t in np.linspace(0, 1, 50)])
    pb = np.array([lb.interpolate(t, normalized=True).coords[0] for t in np.linspace(0, 1, 50)])
    d = np.linalg.norm(pa[:, None] - pb[None], axis=-1)
    return float(max(d.min(0).max(), d.min(1).max()))


def test_round_trip_calibration_images_and_gt(exported, tmp_path):
    root, datasets, _ = exported
    ds = NuScenes(root, "mini_val", "v1.0-mini", image_size=LOAD, cache_dir=tmp_path)
    synth = datasets["val"]
    assert len(ds) == 3 and ds.cameras == CAMERAS
    rig = synth.rig.resized(*LOAD)
    for i in range(3):
        item = ds[i]
        # calibration: composed through each camera's own ego pose back to SynthRoad's rig, intrinsics scaled
        torch.testing.assert_close(item["ego_T_cam"], rig.ego_T_cam.float(), atol=1e-4, rtol=0)
        torch.testing.assert_close(item["intrinsics"], rig.intrinsics.float(), atol=1e-3, rtol=0)
        # images: the render resized the same way, to JPEG tolerance
        images, gt_pts, gt_labels, scene = synth.render_uint8(i)
        ref = np.stack([cv2.resize(im, LOAD[::-1], interpolation=cv2.INTER_AREA) for im in images])
        got = item["images"].permute(0, 2, 3, 1).numpy() * 255.0
        assert item["images"].shape == (6, 3, *LOAD)
        assert np.abs(got - ref).mean() < 4.0
        # GT: the shared rules on SynthRoad's own geometry (exactly, up to float32 and the map-frame round
        # trip) ...
        scene = scene if scene is not None else synth.scene(i)
        # (the map stores lane and road dividers in two layers, so the order of dividers may differ)
        want_pts, want_labels = map_instances(scene_map_geometry(scene), np.eye(4))
        assert sorted(item["gt_labels"].tolist()) == sorted(want_labels.tolist())
        for p, lab in zip(item["gt_pts"], item["gt_labels"].tolist()):
            same = [w for w, q in zip(want_pts, want_labels) if q == lab and w.shape == p.shape]
            assert any(np.abs(w - p).max() < 2e-3 for w in same)
        # ... and SynthRoad's own GT to the 0.2 m boundary cut at the window edge
        assert sorted(item["gt_labels"].tolist()) == sorted(np.asarray(gt_labels).tolist())
        for lab in (0, 1, 2):
            mine = [p for p, q in zip(item["gt_pts"], item["gt_labels"].tolist()) if q == lab]
            theirs = [p for p, q in zip(gt_pts, gt_labels) if q == lab]
            for p in mine:
                assert min(_chamfer(p, t) for t in theirs) < 0.25


def test_index_is_built_once_and_cached(exported, tmp_path):
    root, _, _ = exported
    NuScenes(root, "mini_train", "v1.0-mini", image_size=LOAD, cache_dir=tmp_path)
    files = list((tmp_path / "index").glob("nuscenes-mini_train-*.json"))
    assert len(files) == 1
    before = files[0].stat().st_mtime_ns
    ds = NuScenes(root, "mini_train", "v1.0-mini", image_size=LOAD, cache_dir=tmp_path)
    assert len(ds) == 2 and files[0].stat().st_mtime_ns == before  # read, not rebuilt


def test_datamodule_batches(exported, tmp_path):
    root, _, _ = exported
    dm = NuScenesDataModule(
        str(root),
        "v1.0-mini",
        "mini_train",
        "mini_val",
        "mini_val",
        image_size=LOAD,
        cache_dir=str(tmp_path),
        batch_size=2,
    )
    batch = next(iter(dm.val_dataloader()))
    assert batch["images"].shape == (2, 6, 3, *LOAD) and batch["intrinsics"].shape == (2, 6, 3, 3)
    assert batch["view_mask"].all() and len(batch["gt_pts"]) == 2


@pytest.fixture()
def broken(exported, tmp_path):
    root, _, _ = exported
    copy = tmp_path / "root"
    shutil.copytree(root, copy)
    return copy


def test_missing_map_expansion_names_file_and_version(broken):
    (broken / "maps" / "expansion" / "synthroad.json").unlink()
    with pytest.raises(ValueError, match=r"map expansion missing: .*synthroad\.json .*v1\.3"):
        NuScenes(broken, "mini_val", "v1.0-mini", image_size=LOAD)


def test_old_map_version(broken):
    path = broken / "maps" / "expansion" / "synthroad.json"
    data = json.loads(path.read_text())
    data["version"] = "1.0"
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=r"synthroad\.json has version 1\.0; v1\.3 or newer"):
        NuScenes(broken, "mini_val", "v1.0-mini", image_size=LOAD)


def _first_val_image(root):
    sd = json.loads((root / "v1.0-mini" / "sample_data.json").read_text())
    samples = {r["token"]: r for r in json.loads((root / "v1.0-mini" / "sample.json").read_text())}
    scenes = {r["token"]: r["name"] for r in json.loads((root / "v1.0-mini" / "scene.json").read_text())}
    return next(
        root / r["filename"] for r in sd if scenes[samples[r["sample_token"]]["scene_token"]] == "scene-0103"
    )


def test_missing_image_names_it_or_is_skipped(broken):
    path = _first_val_image(broken)
    path.unlink()
    with pytest.raises(ValueError, match=f"image {path} is missing"):
        NuScenes(broken, "mini_val", "v1.0-mini", image_size=LOAD)
    ds = NuScenes(broken, "mini_val", "v1.0-mini", image_size=LOAD, skip_missing=True)
    assert len(ds) == 2 and ds.dropped == {"missing_image": 1}


def test_corrupt_jpeg(broken):
    path = _first_val_image(broken)
    path.write_bytes(path.read_bytes()[:200])  # truncated
    with pytest.raises(ValueError, match=f"image {path} is corrupt"):
        NuScenes(broken, "mini_val", "v1.0-mini", image_size=LOAD)


def test_corrupt_jpeg_content_at_load_time(broken):
    path = _first_val_image(broken)
    data = bytearray(path.read_bytes())
    data[2:-2] = b"\x00" * (len(data) - 4)  # markers kept, content garbage
    path.write_bytes(bytes(data))
    ds = NuScenes(broken, "mini_val", "v1.0-mini", image_size=LOAD)
    with pytest.raises(ValueError, match="not a decodable JPEG"):
        ds[0]
    ds = NuScenes(broken, "mini_val", "v1.0-mini", image_size=LOAD, skip_missing=True)
    item = ds[0]
    assert item["view_mask"].sum() == 5 and ds.load_failures == 1


def test_dangling_token(broken):
    path = broken / "v1.0-mini" / "sample_data.json"
    rows = json.loads(path.read_text())
    rows[0]["ego_pose_token"] = "f" * 32
    path.write_text(json.dumps(rows))
    with pytest.raises(ValueError, match="unknown ego_pose token 'f{32}'"):
        NuScenes(broken, "mini_train", "v1.0-mini", image_size=LOAD)


def test_unknown_split_camera_and_version(exported):
    root, _, _ = exported
    with pytest.raises(ValueError, match="unknown split 'minival'"):
        NuScenes(root, "minival", "v1.0-mini", image_size=LOAD)
    with pytest.raises(ValueError, match="unknown camera 'CAM_TOP'"):
        NuScenes(root, "mini_val", "v1.0-mini", image_size=LOAD, cameras=("CAM_FRONT", "CAM_TOP"))
    with pytest.raises(ValueError, match="v1.0-trainval is not a directory"):
        NuScenes(root, "val", "v1.0-trainval", image_size=LOAD)


def _rewrite(root, table, change):
    path = root / "v1.0-mini" / f"{table}.json"
    rows = json.loads(path.read_text())
    change(rows)
    path.write_text(json.dumps(rows))
    return rows


def test_a_missing_calibrated_sensor_names_the_token(broken):
    _rewrite(broken, "calibrated_sensor", lambda rows: rows.pop(0))
    with pytest.raises(ValueError, match=r"sample_data \w+ refers to unknown calibrated_sensor token '\w+'"):
        NuScenes(broken, "mini_val", "v1.0-mini", image_size=LOAD)
    # every sample uses that camera calibration: all dropped, which is an error of its own
    with pytest.raises(ValueError, match=r"no samples; every one was dropped \({'dangling_token': 3}"):
        NuScenes(broken, "mini_val", "v1.0-mini", image_size=LOAD, skip_missing=True)


def test_a_scene_without_samples_is_named_or_skipped(broken):
    def empty(rows):
        rows[0]["first_sample_token"] = ""

    rows = _rewrite(broken, "scene", empty)
    split = "mini_val" if rows[0]["name"] in official_splits()["mini_val"] else "mini_train"
    with pytest.raises(ValueError, match=f"scene {rows[0]['name']} has no samples"):
        NuScenes(broken, split, "v1.0-mini", image_size=LOAD)
    ds = NuScenes(broken, split, "v1.0-mini", image_size=LOAD, skip_missing=True)
    assert ds.dropped == {"empty_scene": 1}


def test_a_root_without_the_splits_scenes_or_samples_is_an_error(broken):
    _rewrite(broken, "scene", lambda rows: [r.update(name="scene-9999") for r in rows])
    with pytest.raises(ValueError, match="holds none of the 2 scenes of split 'mini_val'"):
        NuScenes(broken, "mini_val", "v1.0-mini", image_size=LOAD)
