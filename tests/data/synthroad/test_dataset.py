import pickle

import numpy as np
import pytest
import torch

from safemap_geo.data import SPLITS, SynthRoad, scene_seed
from safemap_geo.data.synthroad.dataset import resolve_rig
from safemap_geo.geometry import CameraRig

SMALL = (64, 112)


def test_item_contract():
    ds = SynthRoad("train", 3, image_size=SMALL)
    it = ds[1]
    n = len(ds.rig)
    assert set(it) == {
        "images",
        "intrinsics",
        "ego_T_cam",
        "camera_names",
        "gt_pts",
        "gt_labels",
        "depth",
        "meta",
    }
    assert it["images"].shape == (n, 3, *SMALL) and it["images"].dtype == torch.float32
    assert 0.0 <= float(it["images"].min()) and float(it["images"].max()) <= 1.0
    assert it["intrinsics"].shape == (n, 3, 3) and it["ego_T_cam"].shape == (n, 4, 4)
    torch.testing.assert_close(it["intrinsics"], CameraRig.nuscenes().resized(*SMALL).intrinsics.float())
    assert it["camera_names"] == CameraRig.nuscenes().names
    assert it["gt_labels"].dtype == torch.int64 and len(it["gt_pts"]) == len(it["gt_labels"])
    assert all(p.dtype == np.float32 and p.shape[1] == 2 for p in it["gt_pts"])
    assert it["meta"] == {"scene_seed": scene_seed(0, "train", 1), "seed": 0, "split": "train", "index": 1}
    assert ds.rig.image_size == SMALL and len(ds) == 3


def test_default_size_is_nuscenes_352x128():
    ds = SynthRoad("val", 1)
    assert ds.image_size == (128, 352) and len(ds.rig) == 6


def test_deterministic_per_seed_split_index():
    a = SynthRoad("val", 4, seed=5, image_size=SMALL)[2]
    b = SynthRoad("val", 4, seed=5, image_size=SMALL)[2]
    assert torch.equal(a["images"], b["images"])
    assert all(np.array_equal(p, q) for p, q in zip(a["gt_pts"], b["gt_pts"]))
    c = SynthRoad("val", 4, seed=6, image_size=SMALL)[2]
    d = SynthRoad("val", 4, seed=5, image_size=SMALL)[3]
    assert not torch.equal(a["images"], c["images"]) and not torch.equal(a["images"], d["images"])


def test_splits_never_share_a_scene():
    seeds = {s: {scene_seed(0, s, i) for i in range(400)} for s in SPLITS}
    assert all(len(v) == 400 for v in seeds.values())
    assert not (seeds["train"] & seeds["val"]) and not (seeds["train"] & seeds["test"])
    assert not (seeds["val"] & seeds["test"])
    assert not seeds["train"] & {scene_seed(1, "train", i) for i in range(400)}


def test_other_rigs_and_sizes():
    ds = SynthRoad("test", 1, rig="argoverse2", image_size=(48, 64))
    it = ds[0]
    assert it["images"].shape == (7, 3, 48, 64) and len(it["camera_names"]) == 7
    rig = CameraRig.from_yaws(["F", "B"], [0.0, 180.0], (40, 60), hfov_deg=90.0)
    it = SynthRoad("test", 1, rig=rig)[0]
    assert it["images"].shape == (2, 3, 40, 60)
    assert resolve_rig(rig, (80, 120)).image_size == (80, 120)


def test_pickle_roundtrip_gives_same_item():
    ds = SynthRoad("train", 2, image_size=(32, 64))
    first = ds[0]
    clone = pickle.loads(pickle.dumps(ds))
    assert clone._renderer is None
    assert torch.equal(clone[0]["images"], first["images"])


def test_bad_arguments():
    with pytest.raises(ValueError, match="split"):
        SynthRoad("training", 1)
    with pytest.raises(ValueError, match="size"):
        SynthRoad("train", -1)
    with pytest.raises(ValueError, match="seed"):
        SynthRoad("train", 1, seed=-2)
    with pytest.raises(ValueError, match="image_size"):
        SynthRoad("train", 1, image_size=(4, 4))
    with pytest.raises(ValueError, match="rig preset"):
        SynthRoad("train", 1, rig="waymo")
    with pytest.raises(ValueError, match="window"):
        SynthRoad("train", 1, window=((1, 0), (0, 1)))
    ds = SynthRoad("train", 2, image_size=(32, 64))
    with pytest.raises(IndexError):
        ds[2]
    with pytest.raises(TypeError):
        ds["0"]
    assert ds[-1]["meta"]["index"] == 1


def test_scene_config_from_a_mapping_and_occluder_flag():
    from omegaconf import OmegaConf

    from safemap_geo.data.synthroad.scene import SceneConfig

    ds = SynthRoad(
        "train",
        1,
        image_size=(32, 64),
        scene_config=OmegaConf.create({"p_junction": 1.0, "lane_width": [3.0, 3.1]}),
    )
    assert ds.scene_config.lane_width == (3.0, 3.1) and ds.scene(0).info["junction"] != "none"
    off = SynthRoad("train", 1, image_size=(32, 64), scene_config=SceneConfig(occluders=False))
    assert off.scene_config.occluders is False  # occluders=None keeps the scene_config's choice
    assert SynthRoad("train", 1, image_size=(32, 64), occluders=False).scene(0).vehicles == []
    with pytest.raises(ValueError, match="scene_config"):
        SynthRoad("train", 1, scene_config="urban")
