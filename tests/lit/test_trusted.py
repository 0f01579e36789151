import pytest
from hydra.utils import get_class, get_method

from safemap_geo.lit.trusted import (
    MOVED_TARGETS,
    TRUSTED_TARGETS,
    UntrustedConfigError,
    vet_resume_state,
    vet_run_config,
    vet_section,
)
from safemap_geo.models import MapTRLite

RIG = {"_target_": "safemap_geo.lit.factories.camera_rig", "preset": "nuscenes", "image_size": [32, 64]}
GRID = {
    "_target_": "safemap_geo.lit.factories.bev_grid",
    "x_range": [-30.0, 30.0],
    "y_range": [-15.0, 15.0],
    "resolution": 3.0,
}
MODEL = {"_target_": "safemap_geo.models.MapTRLite", "rig": RIG, "grid": GRID, "num_vec": 10}
DATA = {"_target_": "safemap_geo.data.SynthRoadDataModule", "rig": RIG, "cache_dir": "/elsewhere/cache"}


def _run_config(**changes):
    cfg = {
        "model_name": "m",
        "seed": 1,
        "model": MODEL,
        "rig": RIG,
        "grid": GRID,
        "data": DATA,
        "optimizer": {"_target_": "torch.optim.AdamW", "_partial_": True, "lr": 1e-3},
    }
    return {**cfg, **changes}


def test_registry_names_the_project_classes():
    kinds = {}
    for target, entry in TRUSTED_TARGETS.items():
        obj = get_class(target) if entry.kind in ("model", "data") else get_method(target)
        kinds.setdefault(entry.kind, []).append(obj)
    assert all(issubclass(c, MapTRLite) for c in kinds["model"])
    assert {c.__name__ for c in kinds["model"]} == {"MapTRLite", "SafeMap"}
    assert {c.__name__ for c in kinds["data"]} == {
        "SynthRoadDataModule",
        "NuScenesDataModule",
        "Argoverse2DataModule",
    }


def test_targets_of_earlier_releases_load_under_their_current_paths():
    assert MOVED_TARGETS["safemap_geo.data.nuscenes.NuScenesDataModule"] == (
        "safemap_geo.data.real.nuscenes.NuScenesDataModule"
    )
    for old, new in MOVED_TARGETS.items():
        assert old not in TRUSTED_TARGETS and new in TRUSTED_TARGETS
        assert get_class(new).__name__ == old.rsplit(".", 1)[1]
    old_data = {**DATA, "_target_": "safemap_geo.data.datamodule.SynthRoadDataModule"}
    vetted, dropped = vet_run_config(_run_config(data=old_data), "old.ckpt")
    assert vetted["data"]["_target_"] == "safemap_geo.data.synthroad.datamodule.SynthRoadDataModule"
    assert vetted["data"]["rig"] == RIG and dropped == ["data.cache_dir"]
    with pytest.raises(UntrustedConfigError, match="safemap_geo.data.vectors.Nope"):
        vet_section({"_target_": "safemap_geo.data.vectors.Nope"}, "data", "old.ckpt")


def test_saved_config_of_the_project_passes_and_drops_its_paths():
    vetted, dropped = vet_run_config(_run_config(), "x.ckpt")
    assert vetted["model"] == MODEL and vetted["optimizer"]["_partial_"] is True  # never built: kept as data
    assert "cache_dir" not in vetted["data"] and dropped == ["data.cache_dir"]
    safemap = {**MODEL, "_target_": "safemap_geo.models.safemap.SafeMap", "init_from": "/their/baseline.ckpt"}
    section, gone = vet_section(safemap, "model", "x.ckpt")
    assert "init_from" not in section and gone == ["init_from"]
    nuscenes = {
        "_target_": "safemap_geo.data.real.nuscenes.NuScenesDataModule",
        "root": "/their/data",
        "cache_dir": "/c",
    }
    section, gone = vet_section(nuscenes, "data", "x.ckpt")  # a dataset root is a path: the user names it
    assert set(section) == {"_target_"} and gone == ["root", "cache_dir"]


@pytest.mark.parametrize(
    ("section", "node", "named"),
    [
        ("model", {"_target_": "shutil.copyfile", "_args_": ["/etc/hostname", "/tmp/x"]}, "shutil.copyfile"),
        ("model", {"_target_": "io.open", "_args_": ["/tmp/victim", "w"]}, "io.open"),
        (
            "model",
            {"_target_": "safemap_geo.utils.io.atomic_write_text", "path": "/tmp/x", "text": ""},
            "safemap_geo.utils.io.atomic_write_text",
        ),
        ("model", {"_target_": "safemap_geo.models.MapCriterion"}, "safemap_geo.models.MapCriterion"),
        ("model", {**MODEL, "rig": {"_target_": "shutil.rmtree", "path": "/tmp/x"}}, "shutil.rmtree"),
        (
            "model",
            {**MODEL, "grid": GRID, "extra": [{"_target_": "os.remove", "path": "/tmp/x"}]},
            "os.remove",
        ),
        (
            "model",
            {**MODEL, "rig": {**RIG, "preset": {"_target_": "io.open", "_args_": ["/tmp/x", "w"]}}},
            "io.open",
        ),
        ("model", RIG, "safemap_geo.lit.factories.camera_rig"),  # a rig where a model belongs
        ("data", {**DATA, "_target_": "io.open"}, "io.open"),
        ("rig", {"_target_": "subprocess.run", "args": ["true"]}, "subprocess.run"),
        ("grid", {**GRID, "_target_": "builtins.eval"}, "builtins.eval"),
    ],
)
def test_targets_outside_the_registry_are_refused_naming_target_and_file(section, node, named):
    with pytest.raises(
        UntrustedConfigError, match=rf"evil.ckpt: refused to build {section}.*{named}.*nothing was called"
    ):
        vet_run_config(_run_config(**{section: node}), "evil.ckpt")


@pytest.mark.parametrize("key", ["_args_", "_partial_", "_recursive_", "_convert_"])
def test_hydra_special_keys_are_refused(key):
    with pytest.raises(UntrustedConfigError, match=rf"model.{key}"):
        vet_section({**MODEL, key: False}, "model", "evil.ckpt")


def test_interpolations_anywhere_are_refused():
    with pytest.raises(UntrustedConfigError, match="model_name.*interpolation"):
        vet_run_config(_run_config(model_name="${oc.env:HOME}"), "evil.ckpt")
    with pytest.raises(UntrustedConfigError, match=r"model.rig.preset.*interpolation"):
        vet_run_config(_run_config(model={**MODEL, "rig": {**RIG, "preset": "${oc.env:HOME}"}}), "evil.ckpt")


def test_missing_sections_and_user_trusted_models():
    cfg = _run_config()
    del cfg["grid"]
    with pytest.raises(ValueError, match="no grid section"):
        vet_run_config(cfg, "x.ckpt")
    mine = {"_target_": "my_lab.MapNet", "rig": RIG}
    with pytest.raises(UntrustedConfigError, match="my_lab.MapNet"):
        vet_section(mine, "model", "x.ckpt")
    assert vet_section(mine, "model", "x.ckpt", trusted_models=["my_lab.MapNet"])[0] == mine


def _cb_state(dirpath, **paths):
    state = {
        "dirpath": dirpath,
        "best_model_path": "",
        "kth_best_model_path": "",
        "last_model_path": "",
        "best_k_models": {},
        "best_model_score": None,
    }
    return {"callbacks": {"ModelCheckpoint{...}": {**state, **paths}}}


def test_resume_state_paths_must_stay_in_the_checkpoint_folder(tmp_path):
    d = str(tmp_path / "run" / "checkpoints")
    vet_resume_state(
        _cb_state(
            d,
            best_model_path=f"{d}/best.ckpt",
            last_model_path=f"{d}/last.ckpt",
            best_k_models={f"{d}/best.ckpt": 0.5},
        ),
        "ok.ckpt",
    )
    vet_resume_state({"callbacks": {"LearningRateMonitor": {}}}, "ok.ckpt")
    for bad in (
        _cb_state(d, best_k_models={f"{d}/../../victim.txt": 0.0}),
        _cb_state(d, kth_best_model_path="/home/someone/important"),
        _cb_state(d, last_model_path="s3://bucket/key"),
        _cb_state(d, best_model_path=d),
    ):
        with pytest.raises(UntrustedConfigError, match="evil.ckpt: refused to resume"):
            vet_resume_state(bad, "evil.ckpt")
