import lightning.pytorch as pl
import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from safemap_geo.data import collate_samples
from safemap_geo.geometry.bev_grid import BevGrid
from safemap_geo.lit.factories import nuscenes_rig
from safemap_geo.lit.module import MapLitModule
from safemap_geo.lit.schedules import warmup_cosine
from safemap_geo.models import MapCriterion, MapTRLite

GRID = BevGrid(resolution=3.0)
RIG = nuscenes_rig((32, 64))


def _tiny_model():
    return MapTRLite(
        RIG,
        GRID,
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


class _Recorder(torch.nn.Module):
    """Wraps a model and records the view masks it is given."""

    def __init__(self, model):
        super().__init__()
        self.inner = model
        self.masks = []

    def forward(self, images, view_mask=None, **calibration):
        self.masks.append(view_mask.clone())
        return self.inner(images, view_mask=view_mask)


def _items(n, start=0):
    g = torch.Generator().manual_seed(start)
    items = []
    for i in range(start, start + n):
        items.append(
            {
                "images": torch.rand(6, 3, 32, 64, generator=g),
                "intrinsics": RIG.intrinsics.float(),
                "ego_T_cam": RIG.ego_T_cam.float(),
                "camera_names": RIG.names,
                "gt_pts": [
                    np.array([[-20.0, 3.0], [20.0, 3.0]], np.float32),
                    np.array([[-20.0, -4.0], [25.0, -5.0]], np.float32),
                ],
                "gt_labels": np.array([0, 2]),
                "meta": {"index": i},
            }
        )
    return items


def _module(model=None, **kw):
    return MapLitModule(
        model=model or _tiny_model(),
        criterion=MapCriterion(grid=GRID),
        optimizer=lambda params: torch.optim.AdamW(params, lr=1e-3, weight_decay=0.01),
        scheduler=lambda opt, total_steps: warmup_cosine(opt, total_steps=total_steps, warmup_steps=1),
        grid=GRID,
        num_pts=8,
        top_k=10,
        **kw,
    )


def _trainer(tmp_path, **kw):
    return pl.Trainer(
        accelerator="cpu",
        logger=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        enable_checkpointing=False,
        num_sanity_val_steps=0,
        default_root_dir=tmp_path,
        **kw,
    )


def test_training_applies_view_masking_deterministically(tmp_path):
    rec = _Recorder(_tiny_model())
    module = _module(rec, view_masking={"prob": 1.0, "k": 2, "seed": 5})
    loader = DataLoader(_items(4), batch_size=2, collate_fn=collate_samples)
    _trainer(tmp_path, max_steps=2, limit_val_batches=0).fit(module, train_dataloaders=loader)
    assert len(rec.masks) == 2
    for m in rec.masks:
        assert m.shape == (2, 6) and ((~m).sum(1) == 2).all()
    again = module.view_masking(6, 0, [0, 1])
    assert torch.equal(again, rec.masks[0])


def test_validation_logs_chamfer_map(tmp_path):
    module = _module()
    train = DataLoader(_items(2), batch_size=2, collate_fn=collate_samples)
    val = DataLoader(_items(3, start=100), batch_size=2, collate_fn=collate_samples)
    trainer = _trainer(tmp_path, max_steps=1)
    trainer.fit(module, train_dataloaders=train, val_dataloaders=val)
    metrics = trainer.callback_metrics
    for key in (
        "val/mAP",
        "val/AP_divider",
        "val/AP_ped_crossing",
        "val/AP_boundary",
        "val/loss",
        "train/loss",
    ):
        assert key in metrics, key
    assert 0.0 <= float(metrics["val/mAP"]) <= 1.0


def test_parameter_groups_scale_backbone_lr():
    module = _module(backbone_lr_mult=0.1)
    module.trainer = None
    opt = module.configure_optimizers()["optimizer"]
    lrs = {g["name"]: g["lr"] for g in opt.param_groups}
    assert lrs["backbone"] == pytest.approx(0.1 * lrs["head"])
    n_backbone = sum(p.numel() for p in module.model.backbone.parameters())
    assert (
        sum(p.numel() for p in next(g for g in opt.param_groups if g["name"] == "backbone")["params"])
        == n_backbone
    )


def test_checkpoint_carries_run_config():
    module = _module(run_config={"model": {"_target_": "x"}, "seed": 1})
    ckpt = {}
    module.on_save_checkpoint(ckpt)
    assert ckpt["run_config"]["seed"] == 1


@pytest.mark.parametrize(
    "kw,match",
    [
        ({"num_pts": 1}, "num_pts"),
        ({"top_k": 0}, "top_k"),
        ({"view_masking": {"prob": 2.0}}, "view_masking.prob"),
        ({"view_masking": {"p": 0.5}}, "unknown keys"),
        ({"backbone_lr_mult": -1.0}, "backbone_lr_mult"),
        ({"num_pts": 20}, "model predicts 8"),
    ],
)
def test_bad_arguments(kw, match):
    args = {"num_pts": 8, "top_k": 10} | kw
    with pytest.raises(ValueError, match=match):
        MapLitModule(
            model=_tiny_model(),
            criterion=MapCriterion(grid=GRID),
            optimizer=torch.optim.AdamW,
            scheduler=None,
            grid=GRID,
            **args,
        )


def test_validation_gathers_ranks_and_drops_padded_duplicates(monkeypatch):
    import safemap_geo.lit.module as mod

    line = np.stack([np.linspace(-20, 20, 10), np.full(10, 2.0)], 1)
    gt = {"pts": [line], "labels": np.array([2])}
    good = {"pts": np.stack([line]), "labels": np.array([2]), "scores": np.array([0.9])}
    bad = {"pts": np.stack([line + 10.0]), "labels": np.array([2]), "scores": np.array([0.9])}
    rank0 = [{"key": 0, "pred": good, "gt": gt}, {"key": 2, "pred": bad, "gt": gt}]
    # rank 1 holds sample 1 and, padded in by the distributed sampler, sample 0 again
    rank1 = [{"key": 1, "pred": good, "gt": gt}, {"key": 0, "pred": good, "gt": gt}]
    monkeypatch.setattr(mod, "_gather_objects", lambda obj: [rank0, rank1])
    module = _module()
    logged = {}
    monkeypatch.setattr(module, "log", lambda name, value, **kw: logged.__setitem__(name, value))
    module._val_records = rank0
    module.on_validation_epoch_end()
    from safemap_geo.lit.metrics import score

    expected = score([good, good, bad], [gt, gt, gt])["mAP"]
    assert logged["val/mAP"] == pytest.approx(expected)
    assert expected != pytest.approx(score([good, good, good, bad], [gt] * 4)["mAP"])
    assert module._val_records == []


def test_lr_mults_add_prefix_groups():
    module = _module(backbone_lr_mult=0.5, lr_mults={"decoder": 10.0})
    module.trainer = None
    opt = module.configure_optimizers()["optimizer"]
    lrs = {g["name"]: g["lr"] for g in opt.param_groups}
    assert set(lrs) == {"head", "backbone", "decoder"}
    assert lrs["decoder"] == pytest.approx(10.0 * lrs["head"])
    assert lrs["backbone"] == pytest.approx(0.5 * lrs["head"])
    decoder = next(g for g in opt.param_groups if g["name"] == "decoder")["params"]
    assert sum(p.numel() for p in decoder) == sum(p.numel() for p in module.model.decoder.parameters())
    total = sum(p.numel() for g in opt.param_groups for p in g["params"])
    assert total == sum(p.numel() for p in module.model.parameters() if p.requires_grad)


@pytest.mark.parametrize(
    "mults,match", [({"decoder": -1.0}, "lr_mults"), ({"nothing_here": 2.0}, "no trainable")]
)
def test_lr_mults_errors(mults, match):
    with pytest.raises(ValueError, match=match):
        module = _module(lr_mults=mults)
        module.trainer = None
        module.configure_optimizers()
