"""LiDAR depth targets of the real readers: the projection and pooling rule on hand-placed points, the file
formats and their bad-data paths, and the round trip of SynthRoad's sweeps through both readers (nuScenes'
``.pcd.bin`` in the sensor frame, Argoverse 2's feather in the ego frame) against SynthRoad's own rendered
depth targets."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch

from safemap_geo.data import SynthRoad
from safemap_geo.data.depth_targets import DEPTH_STRIDE, scatter_min_depth
from safemap_geo.data.real.argoverse2 import CAMERAS as AV2_CAMERAS
from safemap_geo.data.real.argoverse2 import Argoverse2
from safemap_geo.data.real.check import check_av2_root, check_nuscenes_root
from safemap_geo.data.real.export_lidar import (
    AV2_EGO_T_LIDAR,
    NUSCENES_EGO_T_LIDAR,
    cast_rays,
    lidar_mount,
    spin_rays,
)
from safemap_geo.data.real.export_nuscenes import export_nuscenes
from safemap_geo.data.real.feather import read_feather
from safemap_geo.data.real.lidar import (
    NEAR_M,
    check_lidar_file,
    lidar_depth,
    read_lidar_points,
    record_depth,
)
from safemap_geo.data.real.nuscenes import NuScenes, NuScenesDataModule

K = np.array([[10.0, 0.0, 15.5], [0.0, 10.0, 7.5], [0.0, 0.0, 1.0]])  # a 32 x 16 image
SIZE = (90, 160)  # the nuScenes export (H, W), read back at the same size
AV2_SIZE = (72, 96)


def _at(u: float, v: float, z: float) -> list[float]:
    """The camera-frame point of depth ``z`` that :data:`K` sends to pixel ``(u, v)``."""
    return [(u - 15.5) * z / 10.0, (v - 7.5) * z / 10.0, z]


def test_hand_placed_points_land_in_their_cells_with_the_minimum_depth():
    pts = np.array(
        [
            _at(3.0, 2.0, 6.0),
            _at(5.4, 6.4, 4.0),  # same cell (0, 0), nearer: the minimum wins
            _at(28.0, 12.0, 12.5),  # cell (1, 3)
            _at(7.6, 2.0, 9.0),  # rounds to column 8: cell (0, 1)
            [0.0, 0.0, -5.0],  # behind the camera
            [0.0, 0.0, 0.5 * NEAR_M],  # in front, nearer than the near limit
            _at(40.0, 8.0, 5.0),  # right of the image
            _at(10.0, -3.0, 5.0),  # above it
        ]
    )
    got = lidar_depth(pts, np.eye(4)[None], K[None], (16, 32))
    want = np.zeros((1, 2, 4), dtype=np.float16)
    want[0, 0, 0], want[0, 1, 3], want[0, 0, 1] = 4.0, 12.5, 9.0
    assert got.dtype == np.float16 and got.shape == (1, 2, 4)
    np.testing.assert_array_equal(got, want)
    # the padding of a fitted image shows nothing: a 16-pixel-wide content drops the point at column 28
    padded = lidar_depth(pts, np.eye(4)[None], K[None], (16, 32), content=np.array([[16, 16]]))
    assert padded[0, 1, 3] == 0 and padded[0, 0, 0] == 4.0
    assert not lidar_depth(np.zeros((0, 3)), np.eye(4)[None], K[None], (16, 32)).any()


def test_a_partial_last_cell_and_bad_shapes():
    got = lidar_depth(np.array([_at(31.0, 15.0, 3.0)]), np.eye(4)[None], K[None], (16, 31 + 1))
    assert got[0, 1, 3] == 3.0
    with pytest.raises(ValueError, match="points must be"):
        lidar_depth(np.zeros((4, 2)), np.eye(4)[None], K[None], (16, 32))
    with pytest.raises(ValueError, match="ego_T_cam"):
        lidar_depth(np.zeros((4, 3)), np.eye(4), K[None], (16, 32))
    with pytest.raises(ValueError, match="content"):
        lidar_depth(np.zeros((4, 3)), np.eye(4)[None], K[None], (16, 32), content=np.array([[40, 16]]))
    pooled = np.full((2, 4), np.inf, dtype=np.float32)
    with pytest.raises(ValueError, match="outside"):
        scatter_min_depth(pooled, np.array([32]), np.array([0]), np.array([1.0]), 8)


def _pcd(path, pts_sensor: np.ndarray) -> None:
    rows = np.column_stack([pts_sensor, np.full(len(pts_sensor), 7.0), np.arange(len(pts_sensor))])
    rows.astype("<f4").tofile(path)


def test_a_rotated_and_translated_sensor_moves_its_points_into_the_cameras(tmp_path):
    ego_T_lidar = lidar_mount((1.0, -0.5, 1.8), 90.0, 10.0)
    # a camera looking along ego x (camera x = -ego y, y = -ego z, z = ego x), 1.5 m up
    ego_T_cam = np.eye(4)
    ego_T_cam[:3, :3] = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    ego_T_cam[:3, 3] = [0.5, 0.0, 1.5]
    cam_pts = np.array([_at(3.0, 2.0, 6.0), _at(28.0, 12.0, 12.5)])
    ego = cam_pts @ ego_T_cam[:3, :3].T + ego_T_cam[:3, 3]
    sensor = (ego - ego_T_lidar[:3, 3]) @ ego_T_lidar[:3, :3]  # inv(ego_T_lidar) applied
    path = tmp_path / "n000__LIDAR_TOP__1.pcd.bin"
    _pcd(path, sensor)
    np.testing.assert_allclose(read_lidar_points(path, "nuscenes", ego_T_lidar), ego, atol=1e-5)
    rec = {
        "token": "t",
        "lidar": {"file": path.name, "ego_T_lidar": ego_T_lidar.tolist()},
        "cameras": [{"width": 32, "height": 16, "ego_T_cam": ego_T_cam.tolist()}],
    }
    got = record_depth(tmp_path, "nuscenes", rec, K[None], (16, 32), pad=False)
    assert got[0, 0, 0] == 6.0 and got[0, 1, 3] == 12.5 and np.count_nonzero(got) == 2
    # the same points read as if the sensor were the ego frame land elsewhere (the transform matters)
    wrong = dict(rec, lidar={"file": path.name, "ego_T_lidar": np.eye(4).tolist()})
    assert not np.array_equal(record_depth(tmp_path, "nuscenes", wrong, K[None], (16, 32), False), got)


def test_a_corrupt_or_missing_pcd_bin_is_named(tmp_path):
    path = tmp_path / "sweep.pcd.bin"
    _pcd(path, np.ones((3, 3)))
    assert check_lidar_file(path, "nuscenes") is None
    with open(path, "ab") as f:
        f.write(b"\x00" * 7)  # 67 bytes: not a whole number of 20-byte points
    assert check_lidar_file(path, "nuscenes") == "corrupt"
    with pytest.raises(ValueError, match=rf"LiDAR file {path}: corrupt"):
        read_lidar_points(path, "nuscenes")
    assert check_lidar_file(tmp_path / "nope.pcd.bin", "nuscenes") == "missing"
    with pytest.raises(ValueError, match="nope.pcd.bin: missing"):
        read_lidar_points(tmp_path / "nope.pcd.bin", "nuscenes")
    with pytest.raises(ValueError, match="unknown format"):
        check_lidar_file(path, "kitti")


def test_rays_hit_the_ground_at_the_mount_height():
    dirs, beams = spin_rays(4, 8)
    assert dirs.shape == (32, 3) and beams.tolist()[:5] == [0, 1, 2, 3, 0]
    np.testing.assert_allclose(np.linalg.norm(dirs, axis=1), 1.0)
    scene = SynthRoad("val", 1, seed=0).scene(0)
    down = np.array([[0.0, 0.0, -1.0], [np.sqrt(0.5), 0.0, -np.sqrt(0.5)], [0.0, 0.0, 1.0]])
    t = cast_rays(scene, np.array([0.0, 0.0, 2.0]), down)
    assert t[0] == pytest.approx(2.0) and t[1] <= 2.0 * np.sqrt(2.0) + 1e-9 and np.isinf(t[2])


def _stats(got: np.ndarray, ref: np.ndarray) -> dict:
    both = (got > 0) & (ref > 0)
    rel = np.abs(got[both] - ref[both]) / ref[both]
    near = (ref > 0) & (ref < 40.0)
    return {
        "median_abs_m": float(np.median(np.abs(got[both] - ref[both]))),
        "rel_p50": float(np.percentile(rel, 50)),
        "rel_p90": float(np.percentile(rel, 90)),
        "covered_near": float((got[near] > 0).mean()),
        "point_in_sky": float(((got > 0) & (ref == 0)).sum() / max(1, (ref == 0).sum())),
        "signed_p02": float(np.percentile((got[both] - ref[both]) / ref[both], 2)),
        "rel_p99": float(np.percentile(rel, 99)),
    }


def _assert_agrees(stats: dict) -> None:
    # measured on these exports (nuScenes 90 x 160, AV2 72 x 96 landscape cameras): median |diff| 0.19 m and
    # 0.08 m, relative p50 0.029 / 0.016, p90 0.131 / 0.080, p99 0.30 / 0.28; 95 % / 92 % of the cells
    # within 40 m covered; 0.1 % / 0.3 % of the sky cells with a point; signed p2 -0.043 / -0.039
    assert stats["median_abs_m"] < 0.5 and stats["rel_p50"] < 0.06 and stats["rel_p90"] < 0.25
    assert stats["covered_near"] > 0.9  # a point in nearly every cell within 40 m
    assert stats["point_in_sky"] < 0.02
    # a point is at most half a pixel from a pixel centre: rarely much nearer than the patch's pixels
    assert stats["signed_p02"] > -0.1


@pytest.fixture(scope="module")
def nuscenes_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("nuscenes_lidar")
    synth = SynthRoad("val", 2, seed=3, image_size=SIZE)
    export_nuscenes(root, {"val": synth}, version="v1.0-mini", seed=1)
    return root, synth


def test_nuscenes_depth_round_trip(nuscenes_root, tmp_path):
    root, synth = nuscenes_root
    ds = NuScenes(root, "mini_val", "v1.0-mini", image_size=SIZE, cache_dir=tmp_path, lidar_depth=True)
    got = np.stack([ds[i]["depth"].float().numpy() for i in range(len(ds))])
    ref = np.stack([synth[i]["depth"].float().numpy() for i in range(len(ds))])
    assert got.shape == ref.shape == (2, 6, -(-SIZE[0] // DEPTH_STRIDE), -(-SIZE[1] // DEPTH_STRIDE))
    _assert_agrees(_stats(got, ref))
    assert "depth" not in NuScenes(root, "mini_val", "v1.0-mini", image_size=SIZE)[0]


def test_nuscenes_batches_carry_depth(nuscenes_root):
    root, _ = nuscenes_root
    dm = NuScenesDataModule(
        str(root), "v1.0-mini", "mini_val", "mini_val", "mini_val", image_size=(48, 80), batch_size=2,
        lidar_depth=True,
    )  # fmt: skip
    dm.setup("fit")
    batch = next(iter(dm.train_dataloader()))
    assert batch["depth"].shape == (2, 6, 6, 10) and batch["depth"].dtype == torch.float16
    assert (batch["depth"] > 0).float().mean() > 0.3


def test_a_bad_nuscenes_sweep_is_named_or_dropped(nuscenes_root, tmp_path):
    src, _ = nuscenes_root
    root = shutil.copytree(src, tmp_path / "copy")
    sweeps = sorted((root / "samples" / "LIDAR_TOP").glob("*.pcd.bin"))
    with open(sweeps[0], "ab") as f:
        f.write(b"\x01\x02\x03")
    with pytest.raises(ValueError, match=rf"LiDAR file {sweeps[0]} is corrupt.*skip_missing=true"):
        NuScenes(root, "mini_val", "v1.0-mini", image_size=SIZE, lidar_depth=True)
    assert len(NuScenes(root, "mini_val", "v1.0-mini", image_size=SIZE)) == 2  # not asked for: not read
    ds = NuScenes(root, "mini_val", "v1.0-mini", image_size=SIZE, lidar_depth=True, skip_missing=True)
    assert len(ds) == 1 and ds.dropped == {"corrupt_lidar": 1}
    sweeps[1].unlink()
    with pytest.raises(ValueError, match=r"every one was dropped \({'corrupt_lidar': 1, 'missing_lidar': 1}"):
        NuScenes(root, "mini_val", "v1.0-mini", image_size=SIZE, lidar_depth=True, skip_missing=True)


def test_a_root_without_sweeps_lacks_them_only_when_depth_is_asked(nuscenes_root, tmp_path):
    src, _ = nuscenes_root
    root = shutil.copytree(src, tmp_path / "copy")
    assert check_nuscenes_root(root, "v1.0-mini", ["mini_val"], lidar_depth=True) == []
    shutil.rmtree(root / "samples" / "LIDAR_TOP")
    assert check_nuscenes_root(root, "v1.0-mini", ["mini_val"]) == []
    problems = check_nuscenes_root(root, "v1.0-mini", ["mini_val"], lidar_depth=True)
    assert problems == [
        f"no LiDAR sweeps in {root / 'samples' / 'LIDAR_TOP'}/ (the depth targets read them; "
        "data.lidar_depth=false reads none)"
    ]
    # tables without a LIDAR_TOP key frame: the sample has no sweep to read
    vdir = root / "v1.0-mini"
    sd = [r for r in json.loads((vdir / "sample_data.json").read_text()) if "LIDAR_TOP" not in r["filename"]]
    (vdir / "sample_data.json").write_text(json.dumps(sd))
    with pytest.raises(ValueError, match="no key-frame LIDAR_TOP sweep"):
        NuScenes(root, "mini_val", "v1.0-mini", image_size=SIZE, lidar_depth=True)


def test_the_export_mounts_are_nuscenes_and_av2_like():
    np.testing.assert_allclose(NUSCENES_EGO_T_LIDAR[:3, 3], [0.94, 0.0, 1.84])
    np.testing.assert_allclose(NUSCENES_EGO_T_LIDAR[:3, :3] @ [0, 1, 0], [1, 0, 0], atol=0.02)  # y forward
    np.testing.assert_allclose(AV2_EGO_T_LIDAR[:3, :3], np.eye(3))


@pytest.fixture(scope="module")
def av2_root(tmp_path_factory):
    pytest.importorskip("pyarrow")  # the [av2] extra (installed by `make install`)
    from safemap_geo.data.real.export_av2 import export_av2

    root = tmp_path_factory.mktemp("av2_lidar")
    synth = SynthRoad("val", 2, seed=5, rig="argoverse2", image_size=AV2_SIZE)
    summary = export_av2(root, {"val": synth}, seed=2)
    return root, synth, summary


def test_sweeps_have_the_av2_columns_in_the_ego_frame(av2_root):
    root, _, summary = av2_root
    sweep = sorted((root / "val" / summary["logs"]["val"][0] / "sensors" / "lidar").glob("*.feather"))[0]
    cols = read_feather(sweep)
    assert set(cols) == {"x", "y", "z", "intensity", "laser_number", "offset_ns"} and len(cols["x"]) > 10_000
    assert np.percentile(cols["z"], 5) == pytest.approx(0.0, abs=1e-3)  # ground returns lie at ego z = 0
    assert cols["laser_number"].max() == 31 and cols["offset_ns"].max() < 100_000_000


def test_av2_depth_round_trip(av2_root, tmp_path):
    root, synth, summary = av2_root
    ds = Argoverse2(root, "val", image_size=AV2_SIZE, cache_dir=tmp_path, lidar_depth=True)
    order = {log: i for i, log in enumerate(summary["logs"]["val"])}
    front = AV2_CAMERAS.index("ring_front_center")
    others = [c for c in range(len(AV2_CAMERAS)) if c != front]
    got, ref = [], []
    for k in range(len(ds)):
        item = ds[k]
        depth = item["depth"].float().numpy()
        assert depth.shape == (7, 9, 12)
        # the portrait front camera (96 x 72 fitted into 96 x 72: scale 0.75, 54 px wide): nothing in the
        # padding right of its content, points within it
        assert not depth[front][:, 7:].any() and depth[front][:, :6].any()
        got.append(depth[others])
        ref.append(synth[order[item["meta"]["scene"]]]["depth"].float().numpy()[others])
    _assert_agrees(_stats(np.stack(got), np.stack(ref)))


def test_a_bad_av2_sweep_is_named_or_dropped_and_checked(av2_root, tmp_path):
    src, _, summary = av2_root
    root = shutil.copytree(src, tmp_path / "copy")
    log = root / "val" / summary["logs"]["val"][0]
    sweep = sorted((log / "sensors" / "lidar").glob("*.feather"))[0]
    sweep.write_bytes(sweep.read_bytes()[:-10])
    with pytest.raises(ValueError, match=rf"sweep \d+: LiDAR file {sweep} is corrupt \(data.skip_missing"):
        Argoverse2(root, "val", image_size=AV2_SIZE, lidar_depth=True)
    assert len(Argoverse2(root, "val", image_size=AV2_SIZE)) == 2  # not asked for: not read
    ds = Argoverse2(root, "val", image_size=AV2_SIZE, lidar_depth=True, skip_missing=True)
    assert len(ds) == 1 and ds.dropped == {"outside_camera_time": 2, "corrupt_lidar": 1}
    assert check_av2_root(root, ["val"]) == []
    assert check_av2_root(root, ["val"], lidar_depth=True) == [
        f"lidar sweep {sweep} is no feather file (the depth targets read them; data.lidar_depth=false reads "
        "none)"
    ]


def test_a_sweep_broken_after_the_scan_raises_or_gives_no_targets(nuscenes_root, tmp_path):
    src, _ = nuscenes_root
    root = shutil.copytree(src, tmp_path / "copy")
    strict = NuScenes(root, "mini_val", "v1.0-mini", image_size=SIZE, lidar_depth=True)
    lenient = NuScenes(root, "mini_val", "v1.0-mini", image_size=SIZE, lidar_depth=True, skip_missing=True)
    path = root / strict.samples[strict.chains[0][0]]["lidar"]["file"]
    path.write_bytes(path.read_bytes()[:-1])
    with pytest.raises(ValueError, match=rf"LiDAR file {path}: corrupt"):
        strict[0]
    item = lenient[0]
    assert item["depth"].shape == (6, 12, 20) and not item["depth"].any() and lenient.load_failures == 1
    assert lenient[1]["depth"].any() and lenient.load_failures == 1


def test_check_data_asks_for_lidar_only_with_depth(nuscenes_root, tmp_path, capsys):
    from safemap_geo.cli.check_data import main

    src, _ = nuscenes_root
    root = shutil.copytree(src, tmp_path / "copy")
    shutil.rmtree(root / "samples" / "LIDAR_TOP")
    args = ["data=nuscenes", f"data.root={root}", "data.version=v1.0-mini"]
    args += ["data.train_split=mini_val", "data.val_split=mini_val", "data.test_split=mini_val"]
    assert main(args) == 0
    capsys.readouterr()
    assert main([*args, "data.lidar_depth=true"]) == 1
    assert f"no LiDAR sweeps in {root / 'samples' / 'LIDAR_TOP'}/" in capsys.readouterr().out
