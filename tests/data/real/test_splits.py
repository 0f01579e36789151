"""Split schemes: the shipped disjoint lists, and the disjoint split read back from SynthRoad's exports."""

from __future__ import annotations

import logging
import shutil
from pathlib import Path

import numpy as np
import pytest

from safemap_geo.data.real.base import index_key
from safemap_geo.data.real.check import check_av2_root, check_nuscenes_root
from safemap_geo.data.real.export import export_synthroad
from safemap_geo.data.real.nuscenes import (
    NuScenes,
    NuScenesDataModule,
    load_tables,
    official_splits,
    pose_matrix,
)
from safemap_geo.data.real.splits import SPLIT_SCHEMES, split_lists, split_source

SIZE = (48, 96)
MIN_GAP_M = 50.0


def test_shipped_disjoint_lists_have_streammapnets_sizes_and_are_disjoint():
    nusc, av2 = split_lists("nuscenes", "disjoint"), split_lists("av2", "disjoint")
    assert (len(nusc["train"]), len(nusc["val"]), len(av2["train"]), len(av2["val"])) == (698, 148, 749, 149)
    for lists in (nusc, av2):
        assert sorted(lists) == ["train", "val"]
        assert not set(lists["train"]) & set(lists["val"])
        assert all(len(set(v)) == len(v) for v in lists.values())
    official = official_splits()
    assert set(nusc["train"]) | set(nusc["val"]) <= set(official["train"]) | set(official["val"])
    assert not (set(nusc["train"]) | set(nusc["val"])) & set(official["test"])
    assert all(len(i) == 36 and i.count("-") == 4 for i in av2["train"] + av2["val"])
    for fmt in ("nuscenes", "av2"):
        assert "StreamMapNet" in split_source(fmt, "disjoint")


def test_index_key_names_the_scheme_only_when_not_official():
    args = ("nuscenes", Path("/r"), "train", ("CAM_FRONT",), ((-30.0, 30.0), (-15.0, 15.0)), False)
    official = index_key(*args, version="v1.0-mini")
    assert "split_scheme" not in official
    assert index_key(*args, "official", version="v1.0-mini") == official
    assert index_key(*args, "disjoint", version="v1.0-mini") == {**official, "split_scheme": "disjoint"}


def test_unknown_scheme_and_split_are_clear_errors(tmp_path):
    with pytest.raises(
        ValueError, match=r"unknown split_scheme 'geo'; valid schemes are \['official', 'disj"
    ):
        NuScenesDataModule(str(tmp_path), split_scheme="geo")
    with pytest.raises(
        ValueError, match=r"unknown split 'mini_train' for split_scheme 'disjoint'; valid.*'val'\]"
    ):
        NuScenesDataModule(str(tmp_path), train_split="mini_train", split_scheme="disjoint")
    with pytest.raises(ValueError, match="unknown split_scheme"):
        export_synthroad(str(tmp_path), "nuscenes", split_scheme="geo")
    assert SPLIT_SCHEMES == ("official", "disjoint")


def _nuscenes_positions(root: Path, version: str, tokens: list[str]) -> np.ndarray:
    """(N, 2) ego positions (m) of the key frames ``tokens``: their CAM_FRONT ``sample_data`` ego poses."""
    tables = load_tables(root, version)
    channel = {
        c["token"]: tables["sensor"][c["sensor_token"]]["channel"]
        for c in tables["calibrated_sensor"].values()
    }
    poses = {}
    for sd in tables["sample_data"].values():
        if sd["is_key_frame"] and channel[sd["calibrated_sensor_token"]] == "CAM_FRONT":
            pose = tables["ego_pose"][sd["ego_pose_token"]]
            poses[sd["sample_token"]] = pose_matrix(pose["rotation"], pose["translation"])[:2, 3]
    return np.array([poses[t] for t in tokens])


def _av2_positions(root: Path, samples: list[dict]) -> np.ndarray:
    """(N, 2) ego positions (m) of AV2 sweep records: the pose of the sweep in its log's own folder (the
    folder the record's images name)."""
    from safemap_geo.data.real.argoverse2 import _LogPoses

    out = []
    for rec in samples:
        log_dir = root / Path(rec["cameras"][0]["file"]).parts[0] / rec["scene"]
        out.append(_LogPoses(log_dir).at(int(rec["timestamp"]))[:2, 3])
    return np.array(out)


def _min_gap(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a[:, None] - b[None], axis=-1).min())


@pytest.fixture(scope="module")
def nuscenes_disjoint(tmp_path_factory):
    root = tmp_path_factory.mktemp("nuscenes_disjoint")
    summary = export_synthroad(
        str(root), "nuscenes", train_size=3, val_size=2, image_size=SIZE, split_scheme="disjoint"
    )
    return root, summary


def test_nuscenes_disjoint_split_loads_from_an_export_and_keeps_val_away_from_train(
    nuscenes_disjoint, tmp_path
):
    root, summary = nuscenes_disjoint
    lists = split_lists("nuscenes", "disjoint")
    assert summary["scenes"]["train"] == list(lists["train"][:3])
    assert summary["scenes"]["val"] == list(lists["val"][:2])
    dm = NuScenesDataModule(
        str(root), version="v1.0-mini", split_scheme="disjoint", image_size=(32, 64), cache_dir=str(tmp_path)
    )
    train, val = dm.dataset("train"), dm.dataset("val")
    assert (len(train), len(val)) == (3, 2)
    assert {r["scene"] for r in train.samples} <= set(lists["train"])
    assert {r["scene"] for r in val.samples} <= set(lists["val"])
    item = val[0]
    assert item["images"].shape == (6, 3, 32, 64) and len(item["gt_pts"]) > 0
    gap = _min_gap(
        _nuscenes_positions(root, "v1.0-mini", [r["token"] for r in val.samples]),
        _nuscenes_positions(root, "v1.0-mini", [r["token"] for r in train.samples]),
    )
    assert gap >= MIN_GAP_M, gap
    # the official lists do not select these scenes; the index of each scheme is its own cache file
    with pytest.raises(ValueError, match="holds none of the 8 scenes of split 'mini_train'"):
        NuScenes(root, "mini_train", version="v1.0-mini", cache_dir=tmp_path)
    assert len(list((tmp_path / "index").glob("nuscenes-train-*.json"))) == 1


def test_check_data_checks_the_schemes_scenes(nuscenes_disjoint, capsys):
    from safemap_geo.cli.check_data import main

    root, _ = nuscenes_disjoint
    args = ["data=nuscenes", f"data.root={root}", "data.version=v1.0-mini", "data.split_scheme=disjoint"]
    assert main(args) == 1
    out = capsys.readouterr().out
    assert "split train (disjoint): 695 of 698 scenes" in out and "split val (disjoint): 146 of 148" in out
    assert main([*args[:-1], "data.split_scheme=geo"]) == 2
    assert "error: unknown split_scheme 'geo'" in capsys.readouterr().err
    problems = check_nuscenes_root(root, "v1.0-mini", ["train", "val"], "disjoint")
    assert len(problems) == 2 and problems[0].startswith(
        "split train (disjoint): 695 of 698 scenes are not in"
    )
    assert (
        "unknown split 'mini_val' for split_scheme 'disjoint'"
        in check_nuscenes_root(root, "v1.0-mini", ["mini_val"], "disjoint")[0]
    )


@pytest.fixture(scope="module")
def av2_disjoint(tmp_path_factory):
    pytest.importorskip("pyarrow")
    root = tmp_path_factory.mktemp("av2_disjoint")
    summary = export_synthroad(
        str(root),
        "av2",
        train_size=3,
        val_size=2,
        rig="argoverse2",
        image_size=(64, 48),
        split_scheme="disjoint",
    )
    return root, summary


def test_av2_disjoint_split_finds_logs_in_any_folder(av2_disjoint, tmp_path, caplog):
    from safemap_geo.data.real.argoverse2 import Argoverse2, Argoverse2DataModule

    src, summary = av2_disjoint
    lists = split_lists("av2", "disjoint")
    assert summary["logs"] == {"train": list(lists["train"][:3]), "val": list(lists["val"][:2])}
    root = Path(shutil.copytree(src, tmp_path / "av2"))
    # a listed log may sit in any official folder: move one train log to test/ and one val log to train/
    (root / "test").mkdir()
    shutil.move(root / "train" / lists["train"][1], root / "test" / lists["train"][1])
    shutil.move(root / "val" / lists["val"][0], root / "train" / lists["val"][0])
    dm = Argoverse2DataModule(str(root), split_scheme="disjoint", image_size=(32, 32), test_split="val")
    with caplog.at_level(logging.WARNING, logger="safemap_geo.data.real.base"):
        train, val = dm.dataset("train"), dm.dataset("val")
    assert sorted(r["scene"] for r in train.samples) == sorted(lists["train"][:3])
    assert sorted(r["scene"] for r in val.samples) == sorted(lists["val"][:2])
    assert train.dropped["log_not_in_root"] == 746 and val.dropped["log_not_in_root"] == 147
    assert sum("log_not_in_root" in r.getMessage() for r in caplog.records) == 2  # once per split
    moved = next(r for r in train.samples if r["scene"] == lists["train"][1])
    assert all(c["file"].startswith(f"test/{lists['train'][1]}/") for c in moved["cameras"])
    item = val[[r["scene"] for r in val.samples].index(lists["val"][0])]
    assert item["images"].shape == (7, 3, 32, 32) and float(item["images"].max()) > 0
    gap = _min_gap(_av2_positions(root, val.samples), _av2_positions(root, train.samples))
    assert gap >= MIN_GAP_M, gap
    # official: the folders as they are now; the two schemes keep separate index keys
    assert len(Argoverse2(root, "test", image_size=(32, 32))) == 1
    assert check_av2_root(root, ["train", "val"], "disjoint") == [
        f"split train (disjoint): 746 of 749 listed logs are in none of {root}/{{train,val,test}}/ "
        f"(first: {lists['train'][3]})",
        f"split val (disjoint): 147 of 149 listed logs are in none of {root}/{{train,val,test}}/ "
        f"(first: {lists['val'][2]})",
    ]


def test_av2_disjoint_split_without_its_logs_names_the_root(av2_disjoint, tmp_path):
    from safemap_geo.data.real.argoverse2 import Argoverse2

    root = tmp_path / "empty"
    (root / "val").mkdir(parents=True)
    with pytest.raises(
        ValueError, match=rf"{root} holds none of the 149 logs of split 'val' \(disjoint scheme\)"
    ):
        Argoverse2(root, "val", split_scheme="disjoint")
    with pytest.raises(ValueError, match=r"unknown split 'test' for split_scheme 'disjoint'"):
        Argoverse2(av2_disjoint[0], "test", split_scheme="disjoint")
