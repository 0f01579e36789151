import json
import os

import pytest
import torch

from safemap_geo.utils.io import (
    UnsafeFileError,
    atomic_open,
    atomic_save_torch,
    atomic_write_json,
    atomic_write_text,
    load_torch_file,
)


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


class _Payload:
    """Unpickling this calls ``open(marker, "w")``: it creates the marker file if anything runs it."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def test_load_torch_file_reads_tensors_and_plain_containers(tmp_path):
    obj = {
        "state_dict": {"w": torch.ones(2)},
        "run_config": {"model": {"_target_": "x"}, "tags": ["a"]},
        "step": 3,
    }
    torch.save(obj, tmp_path / "ok.ckpt")
    back = load_torch_file(tmp_path / "ok.ckpt")
    assert torch.equal(back["state_dict"]["w"], torch.ones(2)) and back["run_config"] == obj["run_config"]


def test_load_torch_file_refuses_a_pickle_payload_without_running_it(tmp_path):
    marker = tmp_path / "marker"
    torch.save({"state_dict": {}, "x": _Payload(marker)}, tmp_path / "evil.ckpt")
    with pytest.raises(UnsafeFileError, match=r"init_from=.*evil.ckpt: refused: .*pickled Python objects"):
        load_torch_file(tmp_path / "evil.ckpt", label="init_from")
    assert not marker.exists()


def test_load_torch_file_errors_name_the_file(tmp_path):
    with pytest.raises(ValueError, match="no such checkpoint file"):
        load_torch_file(tmp_path / "nope.ckpt")
    (tmp_path / "junk.ckpt").write_bytes(b"\x00not a torch file")
    with pytest.raises(ValueError, match=r"junk.ckpt: not a readable checkpoint") as info:
        load_torch_file(tmp_path / "junk.ckpt")
    assert not isinstance(info.value, UnsafeFileError)


def test_directory_lock_is_exclusive_and_released(tmp_path):
    from safemap_geo.utils.io import DirectoryLock

    with DirectoryLock(tmp_path) as held:
        with pytest.raises(
            ValueError, match=rf"{tmp_path} is in use by another process \(pid {os.getpid()}\)"
        ):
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


def test_atomic_writes_get_the_umask_mode_or_keep_the_replaced_files(tmp_path):
    import os

    old = os.umask(0o022)
    try:
        new = atomic_write_text(tmp_path / "new.md", "x")
        assert new.stat().st_mode & 0o777 == 0o644  # as open() would create it, not mkstemp's 0600
        private = tmp_path / "private.json"
        private.write_text("{}")
        private.chmod(0o600)
        atomic_write_json(private, {"a": 1})
        assert private.stat().st_mode & 0o777 == 0o600 and json.loads(private.read_text()) == {"a": 1}
    finally:
        os.umask(old)


def _append_many(path: str, tag: int, count: int) -> None:
    from safemap_geo.utils.io import append_json_record

    for i in range(count):
        append_json_record(path, {"tag": tag, "i": i})


def test_appends_from_several_processes_are_all_kept(tmp_path):
    import multiprocessing

    path = str(tmp_path / "ledger.json")
    ctx = multiprocessing.get_context("spawn")
    procs = [ctx.Process(target=_append_many, args=(path, tag, 40)) for tag in range(3)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(60)
    assert all(p.exitcode == 0 for p in procs)
    records = json.loads(open(path).read())
    assert sorted((r["tag"], r["i"]) for r in records) == [(t, i) for t in range(3) for i in range(40)]
