import numpy as np
import torch

from safemap_geo.data import collate_samples
from safemap_geo.geometry.bev_grid import BevGrid
from safemap_geo.lit.factories import nuscenes_rig
from safemap_geo.lit.module import MapLitModule
from safemap_geo.lit.schedules import warmup_cosine
from safemap_geo.models import MapCriterion, MapTRLite

GRID = BevGrid(resolution=3.0)
RIG = nuscenes_rig((32, 64))


def _item(i, depth=True):
    g = torch.Generator().manual_seed(i)
    item = {
        "images": torch.rand(6, 3, 32, 64, generator=g),
        "intrinsics": RIG.intrinsics.float(),
        "ego_T_cam": RIG.ego_T_cam.float(),
        "camera_names": RIG.names,
        "gt_pts": [np.array([[-20.0, 3.0], [20.0, 3.0]], np.float32)],
        "gt_labels": np.array([0]),
        "meta": {"index": i},
    }
    if depth:
        item["depth"] = torch.full((6, 4, 8), 5.0 + i, dtype=torch.float16)
    return item


def _module(weight_depth):
    model = MapTRLite(
        RIG, GRID, num_vec=6, pv_channels=8, bev_channels=8, heights=(0.0,), backbone_widths=(8, 8, 16),
        bev_mid_channels=8, d_model=16, num_layers=2, num_heads=2, ffn_dim=32, num_pts=8, depth_bins=10,
    )  # fmt: skip
    return MapLitModule(
        model=model,
        criterion=MapCriterion(grid=GRID, weight_depth=weight_depth),
        optimizer=lambda params: torch.optim.AdamW(params, lr=1e-3),
        scheduler=lambda opt, total_steps: warmup_cosine(opt, total_steps=total_steps, warmup_steps=1),
        grid=GRID,
        num_pts=8,
        top_k=10,
    )


def test_targets_carry_the_batch_depth_to_the_criterion():
    module = _module(3.0)
    batch = collate_samples([_item(0), _item(1)])
    targets = module._targets(batch)
    assert [float(t["depth"][0, 0, 0]) for t in targets] == [5.0, 6.0]
    loss = module.training_step(batch, 0)
    assert loss is not None and torch.isfinite(loss)
    losses = module.criterion(module.model(batch["images"]), targets)
    assert float(losses["loss_depth"].detach()) > 0
    assert all("depth" not in t for t in module._targets(collate_samples([_item(0, depth=False)])))
