"""safemap-check-data: every layout mistake of a real-data root is one line naming the path."""

from __future__ import annotations

import json
import shutil

import pytest

from safemap_geo.cli.check_data import main
from safemap_geo.data.real.check import check_av2_root, check_nuscenes_root
from safemap_geo.data.real.export import export_synthroad


@pytest.fixture(scope="module")
def roots(tmp_path_factory):
    out = tmp_path_factory.mktemp("roots")
    export_synthroad(str(out / "nuscenes"), "nuscenes", train_size=0, val_size=2, image_size=(48, 96))
    export_synthroad(str(out / "av2"), "av2", train_size=0, val_size=1, rig="argoverse2", image_size=(64, 48))
    return out


@pytest.fixture
def nuscenes(roots, tmp_path):
    return shutil.copytree(roots / "nuscenes", tmp_path / "nuscenes")


@pytest.fixture
def av2(roots, tmp_path):
    return shutil.copytree(roots / "av2", tmp_path / "av2")


def test_a_complete_root_has_no_problem(roots, capsys):
    assert check_nuscenes_root(roots / "nuscenes", "v1.0-mini", ["mini_val"]) == []
    assert check_av2_root(roots / "av2", ["val"]) == []
    args = ["data=nuscenes", f"data.root={roots / 'nuscenes'}", "data.version=v1.0-mini"]
    args += ["data.train_split=mini_val", "data.val_split=mini_val", "data.test_split=mini_val"]
    assert main(args) == 0
    assert capsys.readouterr().out.strip().endswith(": ok")


def test_nuscenes_layout_mistakes_are_one_line_each(nuscenes):
    maps = sorted((nuscenes / "maps" / "expansion").glob("*.json"))
    maps[0].unlink()
    shutil.rmtree(nuscenes / "samples" / "CAM_BACK")
    (nuscenes / "v1.0-mini" / "sensor.json").unlink()
    problems = check_nuscenes_root(nuscenes, "v1.0-mini", ["mini_val", "val", "nope"])
    assert any(str(maps[0]) in p and "map expansion v1.3" in p for p in problems)
    assert any("samples/CAM_BACK" in p for p in problems)
    assert any(p == f"missing table {nuscenes / 'v1.0-mini' / 'sensor.json'}" for p in problems)
    # the mini_val scenes are val scenes; the other 148 are not in a mini root
    assert any(p.startswith("split val: 148 of 150 scenes are not in") for p in problems)
    assert any(p.startswith("unknown split 'nope'") for p in problems)
    assert len(problems) == 5
    assert check_nuscenes_root(nuscenes, "v1.0-trainval")[0].startswith(f"no {nuscenes / 'v1.0-trainval'}/")
    assert check_nuscenes_root(nuscenes / "nothing", "v1.0-mini") == [
        f"data.root {nuscenes / 'nothing'} is not a directory"
    ]


def test_an_old_or_broken_map_expansion_is_named(nuscenes):
    path = sorted((nuscenes / "maps" / "expansion").glob("*.json"))[0]
    data = json.loads(path.read_text())
    path.write_text(json.dumps({**data, "version": "1.2"}))
    assert check_nuscenes_root(nuscenes, "v1.0-mini") == [
        f"map expansion {path} has version 1.2; v1.3 or newer is required"
    ]
    path.write_text("{ truncated")
    assert check_nuscenes_root(nuscenes, "v1.0-mini") == [
        f"{path} is not readable JSON (JSONDecodeError); download it again"
    ]


def test_av2_layout_mistakes_are_one_line_each(av2, capsys):
    log = next((av2 / "val").iterdir())
    (log / "calibration" / "intrinsics.feather").unlink()
    for p in (log / "sensors" / "cameras" / "ring_rear_left").glob("*.jpg"):
        p.unlink()
    for p in (log / "map").glob("*.json"):
        p.unlink()
    problems = check_av2_root(av2, ["val", "train"])
    assert problems == [
        f"missing file {log / 'calibration' / 'intrinsics.feather'}",
        f"no {log / 'map'}/log_map_archive_*.json (the log's vector map)",
        f"no images in {log / 'sensors' / 'cameras' / 'ring_rear_left'}/",
        f"no logs in {av2 / 'train'}/ (data.root must hold train/<log id>/)",
    ]
    assert main(["data=av2", f"data.root={av2}", "data.train_split=val"]) == 1
    out = capsys.readouterr().out.splitlines()
    assert out[-1] == f"{av2}: 3 problem(s)" and len(out) == 4


def test_usage_errors_are_one_line(capsys):
    assert main(["data=nuscenes"]) == 2
    assert capsys.readouterr().err.strip() == (
        "error: data.root is required: safemap-check-data data=nuscenes data.root=<root>"
    )
    assert main(["data=nope", "data.root=/x"]) == 2
    assert capsys.readouterr().err.count("\n") == 1
