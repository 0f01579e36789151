import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from safemap_geo.data import SynthRoad, SynthRoadDataModule, collate_samples


def test_collate_keeps_variable_gt_counts():
    ds = SynthRoad("train", 4, image_size=(32, 64))
    items = [ds[i] for i in range(3)]
    batch = collate_samples(items)
    assert batch["images"].shape == (3, 6, 3, 32, 64)
    assert batch["intrinsics"].shape == (3, 6, 3, 3) and batch["ego_T_cam"].shape == (3, 6, 4, 4)
    assert batch["view_mask"].shape == (3, 6) and batch["view_mask"].all()
    assert [len(p) for p in batch["gt_pts"]] == [len(it["gt_pts"]) for it in items]
    assert all(lab.dtype == torch.int64 for lab in batch["gt_labels"])
    assert [m["index"] for m in batch["meta"]] == [0, 1, 2]
    masked = dict(items[0], view_mask=torch.tensor([True, False, True, True, True, True]))
    assert not collate_samples([masked, items[1]])["view_mask"][0, 1]


def test_collate_errors():
    ds = SynthRoad("train", 1, image_size=(32, 64))
    other = SynthRoad("train", 1, image_size=(32, 48))
    with pytest.raises(ValueError, match="empty"):
        collate_samples([])
    with pytest.raises(ValueError, match="images"):
        collate_samples([ds[0], other[0]])


def test_datamodule_loaders_and_seeded_shuffle():
    dm = SynthRoadDataModule(
        train_size=6,
        val_size=2,
        test_size=2,
        batch_size=2,
        num_workers=0,
        seed=1,
        image_size=OmegaConf.create([32, 64]),
        rig="nuscenes",
    )
    dm.setup("fit")
    assert set(dm.datasets) == {"train", "val"}
    order = [[m["index"] for m in b["meta"]] for b in dm.train_dataloader()]
    again = [[m["index"] for m in b["meta"]] for b in dm.train_dataloader()]
    assert order == again and sorted(sum(order, [])) == list(range(6))
    val = next(iter(dm.val_dataloader()))
    assert val["images"].shape == (2, 6, 3, 32, 64) and [m["split"] for m in val["meta"]] == ["val", "val"]
    dm.setup("test")
    assert next(iter(dm.test_dataloader()))["meta"][0]["split"] == "test"
    assert np.isfinite(val["images"].numpy()).all()


def test_datamodule_passes_dataset_kwargs():
    dm = SynthRoadDataModule(
        train_size=1, val_size=1, test_size=1, image_size=(32, 64), dataset_kwargs={"occluders": False}
    )
    assert dm.dataset("train").scene_config.occluders is False


def test_datamodule_bad_arguments():
    with pytest.raises(ValueError, match="batch_size"):
        SynthRoadDataModule(batch_size=0)
    with pytest.raises(ValueError, match="split"):
        SynthRoadDataModule(image_size=(32, 64)).dataset("holdout")


def test_training_loader_resumes_mid_epoch_and_refuses_another_loader():
    from safemap_geo.data import ResumableDataLoader, ResumableSampler

    data = list(range(10))

    def loader(seed=3, batch_size=3):
        return ResumableDataLoader(
            data,
            sampler=ResumableSampler(data, shuffle=True, seed=seed),
            batch_size=batch_size,
            collate_fn=list,
        )

    full = loader()
    full.sampler.set_epoch(1)
    epoch1 = list(full)
    assert sorted(i for b in epoch1 for i in b) == data and len(epoch1) == 4
    first = loader()
    first.sampler.set_epoch(1)
    it = iter(first)
    seen = [next(it), next(it)]
    state = first.state_dict()
    assert (state["epoch"], state["batches"]) == (1, 2)
    resumed = loader()
    resumed.load_state_dict(state)
    assert seen + list(resumed) == epoch1  # the rest of epoch 1, nothing repeated or lost
    assert resumed.state_dict()["batches"] == 4
    done = loader()
    done.load_state_dict(resumed.state_dict())  # a used-up epoch resumes at the start of the next one
    nxt = loader()
    nxt.sampler.set_epoch(2)
    assert list(done) == list(nxt)
    with pytest.raises(ValueError, match="batch_size"):
        loader(batch_size=2).load_state_dict(state)
    with pytest.raises(ValueError, match="seed"):
        loader(seed=4).load_state_dict(state)
