import lightning.pytorch as pl
import pytest
import torch
from torch.utils.data import DataLoader, TensorDataset

from safemap_geo.lit.checkpoint import (
    AtomicModelCheckpoint,
    find_checkpoint,
    load_checkpoint,
    resolve_ckpt_path,
)


class _Tiny(pl.LightningModule):
    def __init__(self):
        super().__init__()
        self.layer = torch.nn.Linear(4, 1)

    def training_step(self, batch, batch_idx):
        x, y = batch
        return torch.nn.functional.mse_loss(self.layer(x), y)

    def configure_optimizers(self):
        return torch.optim.AdamW(self.parameters(), lr=1e-2)


def _loader():
    g = torch.Generator().manual_seed(0)
    return DataLoader(
        TensorDataset(torch.randn(32, 4, generator=g), torch.randn(32, 1, generator=g)), batch_size=4
    )


def _fit(tmp_path, max_steps, ckpt_path=None):
    cb = AtomicModelCheckpoint(
        dirpath=tmp_path / "checkpoints",
        save_last=True,
        every_n_train_steps=1,
        save_top_k=0,
        enable_version_counter=False,
    )
    trainer = pl.Trainer(
        max_steps=max_steps,
        accelerator="cpu",
        logger=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        callbacks=[cb],
        num_sanity_val_steps=0,
    )
    trainer.fit(_Tiny(), train_dataloaders=_loader(), ckpt_path=ckpt_path)
    return trainer


def test_atomic_checkpoint_writes_last_without_temp_files(tmp_path):
    _fit(tmp_path, 3)
    files = sorted(p.name for p in (tmp_path / "checkpoints").iterdir())
    assert files == ["last.ckpt"]
    ckpt = load_checkpoint(tmp_path / "checkpoints" / "last.ckpt")
    assert ckpt["global_step"] == 3


def test_resume_continues_global_step_and_optimizer_state(tmp_path):
    _fit(tmp_path, 2)
    last = resolve_ckpt_path("last", tmp_path)
    assert last == str(tmp_path / "checkpoints" / "last.ckpt")
    trainer = _fit(tmp_path, 5, ckpt_path=last)
    assert trainer.global_step == 5
    ckpt = load_checkpoint(last)
    assert ckpt["global_step"] == 5
    # AdamW counts its own steps: 5 only if the state of the first 2 steps was restored
    steps = {float(s["step"]) for s in ckpt["optimizer_states"][0]["state"].values()}
    assert steps == {5.0}


def test_failed_write_keeps_previous_checkpoint(tmp_path, monkeypatch):
    trainer = _fit(tmp_path, 2)
    last = tmp_path / "checkpoints" / "last.ckpt"
    before = last.read_bytes()
    cb = trainer.checkpoint_callback

    def broken_save(filepath, weights_only=False, storage_options=None):
        with open(filepath, "wb") as f:
            f.write(b"half a checkpoint")
        raise OSError("disk full")

    monkeypatch.setattr(trainer, "save_checkpoint", broken_save)
    with pytest.raises(OSError, match="disk full"):
        cb._save_checkpoint(trainer, str(last))
    assert last.read_bytes() == before
    assert not list(last.parent.glob("*.tmp"))


def test_resolve_ckpt_path(tmp_path):
    assert resolve_ckpt_path(None, tmp_path) is None
    assert resolve_ckpt_path("last", tmp_path) is None
    with pytest.raises(ValueError, match="no checkpoint"):
        resolve_ckpt_path("last", tmp_path, must_exist=True)
    with pytest.raises(ValueError, match="no such checkpoint"):
        resolve_ckpt_path(tmp_path / "nope.ckpt", tmp_path)
    with pytest.raises(ValueError, match="last.ckpt"):
        resolve_ckpt_path(tmp_path, tmp_path)


def test_load_checkpoint_rejects_corrupt_files(tmp_path):
    bad = tmp_path / "bad.ckpt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="not a readable checkpoint"):
        load_checkpoint(bad)
    torch.save({"weights": torch.zeros(1)}, tmp_path / "plain.ckpt")
    with pytest.raises(ValueError, match="not a Lightning checkpoint"):
        load_checkpoint(tmp_path / "plain.ckpt")


def test_find_checkpoint_follows_the_preference_order(tmp_path):
    ckpts = tmp_path / "run" / "checkpoints"
    ckpts.mkdir(parents=True)
    (ckpts / "last.ckpt").write_bytes(b"l")
    run = tmp_path / "run"
    assert find_checkpoint(run, prefer=("best", "last")) == ckpts / "last.ckpt"  # no best yet: last
    (ckpts / "best.ckpt").write_bytes(b"b")
    assert find_checkpoint(run, prefer=("best", "last")) == ckpts / "best.ckpt"
    assert find_checkpoint(run, prefer=("last",)) == ckpts / "last.ckpt"
    assert find_checkpoint(run) == ckpts / "last.ckpt"  # the default resumes
    assert find_checkpoint(ckpts, prefer=("best",)) == ckpts / "best.ckpt"  # the checkpoints/ folder itself
    assert find_checkpoint(ckpts / "best.ckpt", prefer=("last",)) == ckpts / "best.ckpt"  # a file is a file
    assert resolve_ckpt_path(run, tmp_path, prefer=("best", "last")) == str(ckpts / "best.ckpt")
    (ckpts / "last.ckpt").unlink()
    with pytest.raises(ValueError, match=r"ckpt_path=.*run: directory has no checkpoints/last.ckpt$"):
        find_checkpoint(run, prefer=("last",))
    with pytest.raises(ValueError, match="prefer must be"):
        find_checkpoint(run, prefer=("newest",))
    with pytest.raises(ValueError, match="prefer must be"):
        find_checkpoint(run, prefer=())


def test_load_checkpoint_refuses_pickled_objects(tmp_path):
    torch.save({"state_dict": {}, "hook": print}, tmp_path / "evil.ckpt")  # a reference to a callable
    with pytest.raises(ValueError, match=r"evil.ckpt: refused: .*pickled Python objects"):
        load_checkpoint(tmp_path / "evil.ckpt")


def test_non_finite_weights_are_never_written(tmp_path):
    trainer = _fit(tmp_path, 2)
    last = tmp_path / "checkpoints" / "last.ckpt"
    before = last.read_bytes()
    with torch.no_grad():
        trainer.lightning_module.layer.weight[0, 0] = float("nan")
    with pytest.raises(FloatingPointError, match="non-finite weights in layer.weight"):
        trainer.checkpoint_callback._save_checkpoint(trainer, str(last))
    assert last.read_bytes() == before
    assert not list(last.parent.glob("*.tmp"))


def test_progress_bar_keeps_epoch_total_and_position_after_a_mid_epoch_resume(tmp_path):
    from safemap_geo.lit.tracking import ResumableProgressBar

    _fit(tmp_path, 3)  # 3 of the epoch's 8 batches
    bar = ResumableProgressBar()
    trainer = pl.Trainer(
        max_steps=5,
        accelerator="cpu",
        logger=False,
        enable_model_summary=False,
        enable_checkpointing=False,  # no checkpoint folder in the working directory
        default_root_dir=tmp_path / "resumed",
        callbacks=[bar],
        num_sanity_val_steps=0,
    )
    trainer.fit(_Tiny(), train_dataloaders=_loader(), ckpt_path=str(tmp_path / "checkpoints" / "last.ckpt"))
    assert trainer.global_step == 5
    tqdm = bar.train_progress_bar
    # 5 steps of the 8-batch epoch were planned; 3 ran before the resume
    assert (tqdm.total, tqdm.initial, tqdm.n) == (5, 3, 5)
    assert tqdm.desc.startswith("Epoch 0")
