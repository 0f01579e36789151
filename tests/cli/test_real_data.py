"""Real-data formats through the normal CLIs: safemap-export, then safemap-train and safemap-eval on the
root."""

from __future__ import annotations

import json

import pytest


@pytest.mark.slow
def test_export_train_and_evaluate_on_a_nuscenes_root(tmp_path, run_cli, tiny_train_overrides):
    root = tmp_path / "nuscenes"
    run_cli(
        "safemap_geo.cli.export",
        f"out={root}",
        "train_size=4",
        "val_size=2",
        "image_size=[64,128]",
        f"hydra.run.dir={tmp_path / 'export'}",
    )
    assert (root / "maps" / "expansion" / "synthroad.json").is_file()
    data = (
        "data=nuscenes",
        f"data.root={root}",
        "data.version=v1.0-mini",
        "data.train_split=mini_train",
        "data.val_split=mini_val",
        "data.test_split=mini_val",
        f"data.cache_dir={tmp_path / 'cache'}",
    )
    run_dir = tmp_path / "run"
    run_cli(
        "safemap_geo.cli.train",
        *tiny_train_overrides,
        *data,
        "trainer.max_steps=2",
        "trainer.val_check_interval=2",
        "model_name=tiny",
        f"hydra.run.dir={run_dir}",
    )
    assert list((tmp_path / "cache" / "index").glob("nuscenes-mini_train-*.json"))
    out = tmp_path / "eval"
    run_cli(
        "safemap_geo.cli.evaluate",
        f"ckpt_path={run_dir}",
        f"hydra.run.dir={out}",
        f"data.root={root}",
        "eval.conditions=[full,missing:CAM_FRONT,random:2,corruption:fog:easy]",
        "eval.num_vis=1",
    )
    rows = json.loads((out / "report.json").read_text())["results"]
    assert [r["condition"] for r in rows] == ["full", "missing:CAM_FRONT", "random:2", "corruption:fog:easy"]
    assert all(r["num_samples"] == 2 and 0.0 <= r["mAP"] <= 1.0 for r in rows)


def test_export_user_errors_are_one_line(tmp_path, capsys):
    from hydra import compose, initialize_config_dir

    from safemap_geo.cli import export as cli

    with initialize_config_dir(config_dir=str(cli.config_dir()), version_base="1.3"):
        cfg = compose("export", overrides=["rig=argoverse2"])
    assert cfg.rig.preset == "argoverse2"  # the rig group, as on the command line
    cfg.out, cfg.format = str(tmp_path), "waymo"
    with pytest.raises(ValueError, match=r"format must be one of \['nuscenes', 'av2'\]"):
        cli.export(cfg)
    cfg.format, cfg.train_size, cfg.val_size = "nuscenes", 0, 0
    with pytest.raises(ValueError, match="nothing to export"):
        cli.export(cfg)


@pytest.mark.slow
def test_export_train_and_evaluate_on_argoverse2_logs(tmp_path, run_cli, tiny_train_overrides):
    pytest.importorskip("pyarrow")
    root = tmp_path / "av2"
    run_cli(
        "safemap_geo.cli.export",
        "format=av2",
        "rig=argoverse2",
        f"out={root}",
        "train_size=4",
        "val_size=2",
        "image_size=[48,64]",
        f"hydra.run.dir={tmp_path / 'export'}",
    )
    assert len(list((root / "val").iterdir())) == 2
    run_dir = tmp_path / "run"
    run_cli(
        "safemap_geo.cli.train",
        *tiny_train_overrides,
        "data=av2",
        f"data.root={root}",
        "data.image_size=[48,64]",
        "trainer.max_steps=2",
        "trainer.val_check_interval=2",
        "model_name=tiny",
        f"hydra.run.dir={run_dir}",
    )
    out = tmp_path / "eval"
    run_cli(
        "safemap_geo.cli.evaluate",
        f"ckpt_path={run_dir}",
        f"hydra.run.dir={out}",
        f"data.root={root}",
        "eval.conditions=[full,missing:ring_front_center]",
        "eval.num_vis=0",
    )
    rows = json.loads((out / "report.json").read_text())["results"]
    assert [r["condition"] for r in rows] == ["full", "missing:ring_front_center"]
    assert all(r["num_samples"] == 2 for r in rows)


@pytest.mark.parametrize("data, preset, cameras", [("nuscenes", "nuscenes", 6), ("av2", "argoverse2", 7)])
def test_real_data_configs_compose(data, preset, cameras):
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.utils import instantiate

    from safemap_geo.utils.paths import config_dir

    GlobalHydra.instance().clear()
    with initialize_config_dir(str(config_dir()), version_base="1.3"):
        cfg = compose("train", overrides=[f"data={data}", "data.root=/nonexistent"])
    GlobalHydra.instance().clear()
    assert cfg.rig.preset == preset and list(cfg.rig.image_size) == list(cfg.data.image_size)
    assert len(cfg.data.cameras) == cameras and cfg.data.skip_missing is False
    rig = instantiate(cfg.rig)
    assert list(rig.names) == list(cfg.data.cameras)  # the model's cameras are the loader's, in its order
