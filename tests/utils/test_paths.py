import pytest

from safemap_geo.utils.paths import config_dir, repo_root


def test_config_dir_has_train_and_eval():
    d = config_dir()
    assert (d / "train.yaml").is_file() and (d / "eval.yaml").is_file()
    assert d.parent == repo_root()


def test_bad_config_dir_env(monkeypatch, tmp_path):
    monkeypatch.setenv("SAFEMAP_CONFIG_DIR", str(tmp_path))
    with pytest.raises(ValueError, match="train.yaml"):
        config_dir()


def test_config_dir_prefers_env_then_installed_configs_then_the_checkout(monkeypatch, tmp_path):
    import safemap_geo.utils.paths as paths

    installed, mine = tmp_path / "site" / "conf", tmp_path / "mine"
    for d in (installed, mine):
        d.mkdir(parents=True)
        (d / "train.yaml").write_text("task_name: train\n")
    monkeypatch.delenv("SAFEMAP_CONFIG_DIR", raising=False)
    assert paths.config_dir() == repo_root() / "conf"  # a source checkout has no safemap_geo/conf
    monkeypatch.setattr(paths, "packaged_config_dir", lambda: installed)
    assert paths.config_dir() == installed  # a wheel install
    monkeypatch.setenv("SAFEMAP_CONFIG_DIR", str(mine))
    assert paths.config_dir() == mine.resolve()
