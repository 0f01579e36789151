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
