import numpy as np
import pytest
import shapely
import torch

from safemap_geo.data import SynthRoad, SynthRoadDataModule, collate_samples
from safemap_geo.data.batching import collate_sequence
from safemap_geo.data.synthroad.scene import generate_scene
from safemap_geo.data.synthroad.sequence import (
    SynthRoadSequence,
    lane_poses,
    pose_matrix,
    transform_scene,
)

SIZE = (48, 96)


@pytest.fixture(scope="module")
def seq_items():
    ds = SynthRoadSequence("val", 3, seed=1, image_size=SIZE, frames=2, occluders=False)
    return ds, [ds[0], ds[1]]


def test_current_frame_is_the_single_frame_item(seq_items):
    ds, items = seq_items
    base = SynthRoad("val", 3, seed=1, image_size=SIZE, occluders=False)
    for i, it in enumerate(items):
        ref = base[i]
        assert torch.equal(it["images"], ref["images"])
        assert torch.equal(it["gt_labels"], ref["gt_labels"])
        assert all(np.array_equal(a, b) for a, b in zip(it["gt_pts"], ref["gt_pts"]))
        assert "prev_images" not in ref and "prev_T_ego" not in ref


def test_sequence_item_shapes_and_determinism(seq_items):
    ds, items = seq_items
    it = items[1]
    assert it["prev_images"].shape == (2, 6, 3, *SIZE) and it["prev_images"].dtype == torch.float32
    assert it["prev_T_ego"].shape == (2, 4, 4)
    again = SynthRoadSequence("val", 3, seed=1, image_size=SIZE, frames=2, occluders=False)[1]
    assert torch.equal(again["prev_images"], it["prev_images"])
    assert torch.equal(again["prev_T_ego"], it["prev_T_ego"])
    # the previous frames differ from the current one (the ego moved) and from each other
    assert (it["prev_images"][0] - it["images"]).abs().mean() > 0.01
    assert (it["prev_images"][1] - it["prev_images"][0]).abs().mean() > 0.01


def test_ego_motion_follows_speed(seq_items):
    ds, items = seq_items
    for it in items:
        v, dt = it["meta"]["speed"], it["meta"]["dt"]
        assert ds.speed[0] <= v <= ds.speed[1]
        ego_T_prev = torch.linalg.inv(it["prev_T_ego"].double())
        # the previous poses lie behind the ego, about v * dt * k away along its lane
        for k in (0, 1):
            x, y = ego_T_prev[k, 0, 3].item(), ego_T_prev[k, 1, 3].item()
            assert x < 0
            assert np.hypot(x, y) == pytest.approx(v * dt * (k + 1), rel=0.05)


def test_lane_poses_zero_distance_is_the_ego():
    sc = generate_scene(123)
    ((x, y, yaw),) = lane_poses(sc, [0.0])
    assert abs(x) < 1e-6 and abs(y) < 1e-6 and abs(yaw) < 1e-9


def test_transform_scene_identity_renders_identically():
    ds = SynthRoad("train", 1, image_size=SIZE)
    sc = ds.scene(0)
    a = ds.renderer.render(sc)
    b = ds.renderer.render(transform_scene(sc, (0.0, 0.0, 0.0)))
    assert np.array_equal(a, b)


def test_transform_scene_composes():
    sc = generate_scene(7)
    p1, p2 = (-3.0, 0.4, 0.05), (-2.0, -0.2, -0.02)
    two = transform_scene(transform_scene(sc, p1), p2)
    m = pose_matrix(*p1) @ pose_matrix(*p2)
    one = transform_scene(sc, (m[0, 3], m[1, 3], np.arctan2(m[1, 0], m[0, 0])))
    for d2, d1 in zip(two.dividers, one.dividers):
        np.testing.assert_allclose(d2.pts, d1.pts, atol=1e-9)
    assert two.road_area.symmetric_difference(one.road_area).area < 1e-6


def test_transform_scene_moves_points_into_the_pose_frame():
    sc = generate_scene(3)
    pose = (-5.0, 1.0, 0.1)
    moved = transform_scene(sc, pose)
    T = np.linalg.inv(pose_matrix(*pose))
    for d, dm in zip(sc.dividers[:3], moved.dividers[:3]):
        homo = np.c_[d.pts, np.zeros(len(d.pts)), np.ones(len(d.pts))]
        np.testing.assert_allclose((homo @ T.T)[:, :2], dm.pts, atol=1e-9)


def test_collate_sequence_and_datamodule():
    dm = SynthRoadDataModule(
        train_size=2,
        val_size=2,
        test_size=2,
        batch_size=2,
        image_size=SIZE,
        sequence={"frames": 1, "dt": 0.5, "speed": [5.0, 6.0]},
        dataset_kwargs={"occluders": False},
    )
    batch = next(iter(dm.val_dataloader()))
    assert batch["prev_images"].shape == (2, 1, 6, 3, *SIZE)
    assert batch["prev_T_ego"].shape == (2, 1, 4, 4)
    assert batch["prev_view_mask"].shape == (2, 1, 6) and bool(batch["prev_view_mask"].all())
    single = SynthRoadDataModule(train_size=2, val_size=2, test_size=2, batch_size=2, image_size=SIZE)
    assert not any(k.startswith("prev_") for k in next(iter(single.val_dataloader())))
    assert collate_sequence([{"images": 0}]) == {}
    with pytest.raises(ValueError, match="some items carry previous frames"):
        collate_samples([dm.dataset("val")[0], single.dataset("val")[0]])


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"frames": 0}, "frames"),
        ({"dt": -1.0}, "dt"),
        ({"speed": (5.0, 2.0)}, "speed"),
        ({"speed": 3}, "speed"),
    ],
)
def test_bad_sequence_options(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SynthRoadSequence("train", 1, image_size=SIZE, **kwargs)


def test_datamodule_rejects_unknown_sequence_key():
    with pytest.raises(ValueError, match="data.sequence: unknown keys"):
        SynthRoadDataModule(sequence={"frame": 2})


def test_gt_instance_ids_follow_map_elements_through_the_frames(seq_items):
    """Every frame's GT carries ids; a previous frame's piece with an id of the current frame lies on that
    current piece (moved into the current frame), and the ids are unique within a frame."""
    ds, items = seq_items
    for it in items:
        meta = it["meta"]
        ids = np.asarray(meta["gt_ids"])
        assert ids.shape == (len(it["gt_pts"]),) and len(set(ids.tolist())) == ids.size
        current = {int(i): np.asarray(p, dtype=np.float64) for i, p in zip(ids, it["gt_pts"])}
        assert len(meta["prev_gt"]) == 2
        shared = 0
        for g, to_prev in zip(meta["prev_gt"], it["prev_T_ego"].double().numpy()):
            assert len(g["ids"]) == len(g["pts"]) == len(g["labels"])
            assert len(set(g["ids"].tolist())) == len(g["ids"])
            to_curr = np.linalg.inv(to_prev)
            for i, p, lab in zip(g["ids"], g["pts"], g["labels"]):
                if int(i) not in current:
                    continue
                shared += 1
                k = list(ids).index(int(i))
                assert int(it["gt_labels"][k]) == int(lab)
                moved = np.asarray(p, dtype=np.float64) @ to_curr[:2, :2].T + to_curr[:2, 3]
                line = shapely.LineString(current[int(i)])
                near = shapely.distance(shapely.points(moved), line)
                assert np.mean(near < 0.05) > 0.5  # the piece overlaps the current one
        assert shared > 0


def test_link_instances_by_hand():
    from safemap_geo.data.synthroad.gt import link_instances

    a = [np.array([[0.0, 0.0], [10.0, 0.0]]), np.array([[0.0, 5.0], [10.0, 5.0]])]
    shift = np.eye(4)
    shift[0, 3] = 4.0  # the later frame's ego is 4 m behind: its points are 4 m ahead in the reference
    b = [
        np.array([[0.0, 5.0], [6.0, 5.0]]),
        np.array([[-4.0, 0.0], [3.0, 0.0]]),
        np.array([[0, 9.0], [5, 9.0]]),
    ]
    ids = link_instances([(a, np.array([0, 0])), (b, np.array([0, 2, 0]))], [np.eye(4), shift])
    assert ids[0].tolist() == [0, 1]
    # b[0] lies on a[1] (shifted: 4..10 at y 5); b[1] is a boundary (other class); b[2] is new
    assert ids[1].tolist() == [1, 2, 3]
