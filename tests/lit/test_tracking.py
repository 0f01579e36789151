"""Tests of safemap_geo.lit.tracking: BEV pictures of validation reach TensorBoard."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from lightning.pytorch.loggers import CSVLogger

from safemap_geo.geometry import BevGrid
from safemap_geo.lit.tracking import BevPictureLogger

pytest.importorskip("tensorboard", reason="the [tracking] extra")


def _sample(key):
    line = np.stack([np.linspace(-20, 20, 5), np.zeros(5)], 1)
    return {
        "key": key,
        "gt": {"pts": [line], "labels": np.array([0])},
        "pred": {"pts": np.stack([line]), "labels": np.array([0]), "scores": np.array([0.9])},
    }


def test_pictures_are_logged_to_tensorboard_only(tmp_path):
    from lightning.pytorch.loggers import TensorBoardLogger
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    tb, csv = TensorBoardLogger(tmp_path, name="tb"), CSVLogger(tmp_path, name="csv")
    trainer = SimpleNamespace(loggers=[csv, tb], is_global_zero=True, sanity_checking=False, global_step=7)
    module = SimpleNamespace(val_samples=[_sample(0), _sample(1), _sample(2)], grid=BevGrid())
    BevPictureLogger(num_samples=2).on_validation_end(trainer, module)
    tb.experiment.flush()
    events = EventAccumulator(tb.log_dir, size_guidance={"images": 0})
    events.Reload()
    assert sorted(events.Tags()["images"]) == ["val/bev_0", "val/bev_1"]
    image = events.Images("val/bev_0")[0]
    assert image.step == 7 and image.width > 100


def test_nothing_without_samples_or_image_loggers(tmp_path):
    csv = CSVLogger(tmp_path, name="csv")
    trainer = SimpleNamespace(loggers=[csv], is_global_zero=True, sanity_checking=False, global_step=1)
    BevPictureLogger().on_validation_end(trainer, SimpleNamespace(val_samples=[_sample(0)], grid=BevGrid()))
    assert not list(tmp_path.rglob("events.out.tfevents*"))
    with pytest.raises(ValueError, match="num_samples"):
        BevPictureLogger(num_samples=-1)
