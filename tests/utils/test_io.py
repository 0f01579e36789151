import json
import os

import pytest
import torch

from safemap_geo.utils.io import atomic_open, atomic_save_torch, atomic_write_json, atomic_write_text


def test_atomic_write_text_and_json(tmp_path):
    p = atomic_write_text(tmp_path / "a" / "b.txt", "hello")
    assert p.read_text() == "hello"
    atomic_write_json(tmp_path / "r.json", {"x": [1, 2]})
    assert json.loads((tmp_path / "r.json").read_text()) == {"x": [1, 2]}


def test_failed_write_keeps_old_file_and_leaves_no_temp(tmp_path):
    target = tmp_path / "f.txt"
    target.write_text("old")
    with pytest.raises(RuntimeError):
        with atomic_open(target) as f:
            f.write("new, half written")
            raise RuntimeError("crash")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["f.txt"]


def test_json_rejects_nan(tmp_path):
    with pytest.raises(ValueError, match="NaN"):
        atomic_write_json(tmp_path / "n.json", {"x": float("nan")})
    assert not (tmp_path / "n.json").exists()


def test_atomic_save_torch_roundtrip(tmp_path):
    atomic_save_torch({"w": torch.arange(3)}, tmp_path / "c.pt")
    assert torch.equal(torch.load(tmp_path / "c.pt")["w"], torch.arange(3))


def test_bad_mode_raises(tmp_path):
    with pytest.raises(ValueError, match="mode"):
        with atomic_open(tmp_path / "x", "a"):
            pass


def test_directory_lock_is_exclusive_and_released(tmp_path):
    from safemap_geo.utils.io import DirectoryLock

    with DirectoryLock(tmp_path) as held:
        with pytest.raises(ValueError, match=rf"{tmp_path} is in use by another process \(pid {os.getpid()}\)"):
            DirectoryLock(tmp_path).acquire()
        assert held.path.read_text().strip() == str(os.getpid())
    DirectoryLock(tmp_path).acquire().release()  # free again once released


def test_check_writable_dir(tmp_path):
    from safemap_geo.utils.io import check_writable_dir

    assert check_writable_dir(tmp_path / "new" / "dir") == tmp_path / "new" / "dir"
    assert list((tmp_path / "new" / "dir").iterdir()) == []  # the probe is gone
    (tmp_path / "file").write_text("x")
    with pytest.raises(ValueError, match="output directory .*file/sub is not writable"):
        check_writable_dir(tmp_path / "file" / "sub")
    with pytest.raises(ValueError, match="MiB free, need at least"):
        check_writable_dir(tmp_path, min_free_bytes=2**62)
