"""MapLitModule with the perspective-view segmentation loss: its targets from the batch's calibration, and a
few training steps end to end."""

import lightning.pytorch as pl
import numpy as np
import torch
from torch.utils.data import DataLoader

from safemap_geo.data import collate_samples
from safemap_geo.geometry.bev_grid import BevGrid
from safemap_geo.lit.factories import nuscenes_rig
from safemap_geo.lit.module import MapLitModule
from safemap_geo.models import MapCriterion, MapTRLite
from safemap_geo.models.pv_targets import build_pv_targets

GRID = BevGrid(resolution=3.0)
RIG = nuscenes_rig((32, 64))
TINY = dict(
    num_vec=6,
    pv_channels=8,
    bev_channels=8,
    heights=(0.0,),
    backbone_widths=(8, 8, 16),
    bev_mid_channels=8,
    d_model=16,
    num_layers=2,
    num_heads=2,
    ffn_dim=32,
    num_pts=8,
)


def _items(n):
    g = torch.Generator().manual_seed(0)
    items = []
    for i in range(n):
        item = {
            "images": torch.rand(6, 3, 32, 64, generator=g),
            "camera_names": RIG.names,
            "gt_pts": [
                np.array([[-20.0, 3.0], [20.0, 3.0]], np.float32),
                np.array([[-20.0, -4.0], [25.0, -5.0]], np.float32),
            ],
            "gt_labels": np.array([0, 2]),
            "meta": {"index": i},
            "intrinsics": RIG.intrinsics.float(),
            "ego_T_cam": RIG.ego_T_cam.float(),
        }
        items.append(item)
    return items


def _module(weight_pv_seg=2.0, pv_seg=True):
    torch.manual_seed(0)
    return MapLitModule(
        model=MapTRLite(RIG, GRID, pv_seg=pv_seg, **TINY),
        criterion=MapCriterion(grid=GRID, weight_pv_seg=weight_pv_seg),
        optimizer=lambda params: torch.optim.AdamW(params, lr=1e-3, weight_decay=0.01),
        scheduler=None,
        grid=GRID,
        num_pts=8,
        top_k=10,
        view_masking={"prob": 1.0, "k": 1, "seed": 0},
    )


def test_targets_carry_pv_masks_only_when_the_loss_needs_them():
    batch = collate_samples(_items(2))
    module = _module()
    outputs = module.model(batch["images"])
    targets = module._targets(batch, outputs)
    expected = build_pv_targets(
        batch["gt_pts"], batch["gt_labels"], batch["intrinsics"], batch["ego_T_cam"], (32, 64), (2, 4)
    )
    assert torch.equal(torch.stack([t["pv_seg"] for t in targets]), expected) and expected.sum() > 0
    assert "pv_seg" not in _module(weight_pv_seg=0.0)._targets(batch, outputs)[0]
    # without per-sample calibration the model's rig draws them
    bare = {k: v for k, v in batch.items() if k not in ("intrinsics", "ego_T_cam")}
    assert torch.equal(torch.stack([t["pv_seg"] for t in module._targets(bare, outputs)]), expected)


def test_training_with_the_pv_seg_loss_runs_and_logs_it(tmp_path):
    module = _module()
    loader = DataLoader(_items(4), batch_size=2, collate_fn=collate_samples)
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
    before = module.model.pv_seg_head[0].weight.detach().clone()
    trainer.fit(
        module, train_dataloaders=loader, val_dataloaders=DataLoader(_items(2), collate_fn=collate_samples)
    )
    loss = trainer.callback_metrics["train/loss_pv_seg"]
    assert torch.isfinite(loss) and float(loss) > 0
    assert torch.isfinite(trainer.callback_metrics["val/loss"])
    assert not torch.equal(before, module.model.pv_seg_head[0].weight)
