"""MapLitModule with the perspective-view segmentation loss: its targets from the batch's calibration, and a
few training steps end to end."""

import lightning.pytorch as pl
import numpy as np
import pytest
import torch
from tiny_models import TINY
from torch.utils.data import DataLoader

from safemap_geo.data import collate_samples
from safemap_geo.lit.module import MapLitModule
from safemap_geo.models import MapCriterion
from safemap_geo.models.pv_targets import build_pv_targets


def _items(rig, n):
    g = torch.Generator().manual_seed(0)
    return [
        {
            "images": torch.rand(len(rig), 3, *rig.image_size, generator=g),
            "camera_names": rig.names,
            "gt_pts": [
                np.array([[-20.0, 3.0], [20.0, 3.0]], np.float32),
                np.array([[-20.0, -4.0], [25.0, -5.0]], np.float32),
            ],
            "gt_labels": np.array([0, 2]),
            "meta": {"index": i},
            "intrinsics": rig.intrinsics,
            "ego_T_cam": rig.ego_T_cam,
        }
        for i in range(n)
    ]


@pytest.fixture
def module(tiny_model, grid):
    def build(weight_pv_seg=2.0):
        return MapLitModule(
            model=tiny_model(pv_seg=True),
            criterion=MapCriterion(grid=grid, weight_pv_seg=weight_pv_seg),
            optimizer=lambda params: torch.optim.AdamW(params, lr=1e-3, weight_decay=0.01),
            scheduler=None,
            grid=grid,
            num_pts=TINY["num_pts"],
            top_k=10,
            view_masking={"prob": 1.0, "k": 1, "seed": 0},
        )

    return build


def test_targets_carry_pv_masks_only_when_the_loss_needs_them(rig, module):
    batch = collate_samples(_items(rig, 2))
    lit = module()
    outputs = lit.model(batch["images"])
    targets = lit._targets(batch, outputs)
    expected = build_pv_targets(
        batch["gt_pts"], batch["gt_labels"], batch["intrinsics"], batch["ego_T_cam"], rig.image_size, (2, 6)
    )
    assert torch.equal(torch.stack([t["pv_seg"] for t in targets]), expected) and expected.sum() > 0
    assert "pv_seg" not in module(weight_pv_seg=0.0)._targets(batch, outputs)[0]
    # without per-sample calibration the model's rig draws them
    bare = {k: v for k, v in batch.items() if k not in ("intrinsics", "ego_T_cam")}
    assert torch.equal(torch.stack([t["pv_seg"] for t in lit._targets(bare, outputs)]), expected)


def test_training_with_the_pv_seg_loss_runs_and_logs_it(tmp_path, rig, module):
    lit = module()
    loader = DataLoader(_items(rig, 4), batch_size=2, collate_fn=collate_samples)
    trainer = pl.Trainer(
        accelerator="cpu",
        logger=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        enable_checkpointing=False,
        num_sanity_val_steps=0,
        default_root_dir=tmp_path,
        max_steps=3,
        log_every_n_steps=1,
    )
    before = lit.model.pv_seg_head[0].weight.detach().clone()
    trainer.fit(
        lit, train_dataloaders=loader, val_dataloaders=DataLoader(_items(rig, 2), collate_fn=collate_samples)
    )
    loss = trainer.callback_metrics["train/loss_pv_seg"]
    assert torch.isfinite(loss) and float(loss) > 0
    assert torch.isfinite(trainer.callback_metrics["val/loss"])
    assert not torch.equal(before, lit.model.pv_seg_head[0].weight)
