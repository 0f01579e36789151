"""Argoverse 2 round trip: SynthRoad exported as sensor logs (feather + map JSON + JPEGs), read back."""

from __future__ import annotations

import json
import shutil

import cv2
import numpy as np
import pytest
import torch
from shapely.geometry import LineString, Point

pytest.importorskip("pyarrow")  # the [av2] extra (installed by `make install`)

from safemap_geo.data import SynthRoad  # noqa: E402
from safemap_geo.data.map_gt import map_instances  # noqa: E402
from safemap_geo.data.real.argoverse2 import CAMERAS, Argoverse2, Argoverse2DataModule, load_av2_map  # noqa: E402
from safemap_geo.data.real.export_av2 import export_av2  # noqa: E402
from safemap_geo.data.real.export_nuscenes import scene_map_geometry  # noqa: E402
from safemap_geo.geometry import scale_intrinsics  # noqa: E402

SIZE = (72, 96)  # landscape cameras (H, W); the front centre is written 96 x 72 (portrait)
LOAD = (48, 64)


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    root = tmp_path_factory.mktemp("av2")
    ds = SynthRoad("val", 2, seed=5, rig="argoverse2", image_size=SIZE)
    summary = export_av2(root, {"val": ds}, seed=2)
    return root, ds, summary


def test_round_trip(exported, tmp_path):
    root, synth, summary = exported
    ds = Argoverse2(root, "val", image_size=LOAD, cache_dir=tmp_path)
    # two logs, each with one sweep matched within 25 ms and one after the last images (dropped and counted)
    assert len(ds) == 2 and ds.dropped == {"outside_camera_time": 2} and ds.cameras == CAMERAS
    order = {log: i for i, log in enumerate(summary["logs"]["val"])}
    rig = synth.rig.resized(*LOAD)  # the landscape cameras keep their aspect: one scale, no padding
    front = CAMERAS.index("ring_front_center")
    for item in (ds[0], ds[1]):
        i = order[item["meta"]["scene"]]
        torch.testing.assert_close(item["ego_T_cam"], rig.ego_T_cam.float(), atol=1e-4, rtol=0)
        others = [c for c in range(7) if c != front]
        torch.testing.assert_close(
            item["intrinsics"][others], rig.intrinsics.float()[others], atol=1e-3, rtol=0
        )
        # portrait 72 x 96 (W x H) fitted into 64 x 48: scale 0.5, the right part padded; K takes the one
        # scale
        kp = synth.rig.intrinsics[front].double().clone()
        kp[0, 2], kp[1, 2] = (SIZE[0] - 1) / 2, (SIZE[1] - 1) / 2
        torch.testing.assert_close(
            item["intrinsics"][front], scale_intrinsics(kp, 0.5, 0.5).float(), atol=1e-3, rtol=0
        )
        front_img = item["images"][front]
        assert front_img[:, :, 36:].abs().max() == 0 and front_img[:, :, :36].mean() > 0.05
        images, _, _, scene = synth.render_uint8(i)
        got = item["images"].permute(0, 2, 3, 1).numpy() * 255.0
        for c in others:
            ref = cv2.resize(images[c], LOAD[::-1], interpolation=cv2.INTER_AREA)
            assert np.abs(got[c] - ref).mean() < 4.0
        scene = scene if scene is not None else synth.scene(i)
        want_pts, want_labels = map_instances(scene_map_geometry(scene), np.eye(4))
        assert sorted(item["gt_labels"].tolist()) == sorted(want_labels.tolist())
        for p, lab in zip(item["gt_pts"], item["gt_labels"].tolist()):
            same = [w for w, q in zip(want_pts, want_labels) if q == lab and w.shape == p.shape]
            assert any(np.abs(w - p).max() < 2e-3 for w in same)


def test_map_keeps_every_painted_boundary_and_drops_unpainted(exported):
    """Each divider is exported in up to three consecutive pieces, each the painted boundary of two lanes
    (their other boundaries unpainted): the map holds two painted lines per piece, each lying on a divider."""
    root, synth, summary = exported
    log = root / "val" / summary["logs"]["val"][0]
    geometry = load_av2_map(log)
    dividers = [LineString(d.pts) for d in synth.scene(0).dividers]
    n = len(geometry.dividers)
    assert n % 2 == 0 and 2 * len(dividers) < n <= 6 * len(dividers)
    city_T_ego = next(_log_pose(log))
    for line in geometry.dividers:
        ego = np.asarray(line.coords)[:, :2] @ city_T_ego[:2, :2] - city_T_ego[:2, 3] @ city_T_ego[:2, :2]
        assert min(max(d.distance(Point(p)) for p in ego) for d in dividers) < 1e-6


def _log_pose(log):
    from safemap_geo.data.real.argoverse2 import read_feather
    from safemap_geo.data.real.base import pose_matrix

    cols = read_feather(log / "city_SE3_egovehicle.feather")
    yield pose_matrix(
        [cols[k][0] for k in ("qw", "qx", "qy", "qz")], [cols[k][0] for k in ("tx_m", "ty_m", "tz_m")]
    )


def test_datamodule_and_errors(exported, tmp_path):
    root, _, summary = exported
    dm = Argoverse2DataModule(str(root), "val", "val", "val", image_size=LOAD, batch_size=2)
    batch = next(iter(dm.val_dataloader()))
    assert batch["images"].shape == (2, 7, 3, *LOAD)
    with pytest.raises(ValueError, match="unknown split 'dev'"):
        Argoverse2(root, "dev", image_size=LOAD)
    with pytest.raises(ValueError, match="unknown camera 'ring_top'"):
        Argoverse2(root, "val", image_size=LOAD, cameras=("ring_front_center", "ring_top"))
    copy = tmp_path / "copy"
    shutil.copytree(root, copy)
    log = copy / "val" / summary["logs"]["val"][0]
    img = next((log / "sensors" / "cameras" / "ring_side_left").glob("*.jpg"))
    img.write_bytes(img.read_bytes()[:100])
    with pytest.raises(ValueError, match=f"image {img} is corrupt"):
        Argoverse2(copy, "val", image_size=LOAD)
    ds = Argoverse2(copy, "val", image_size=LOAD, skip_missing=True)
    assert len(ds) == 1 and ds.dropped == {"outside_camera_time": 2, "corrupt_image": 1}
    next(log.glob("map/*.json")).unlink()
    with pytest.raises(ValueError, match="no map/log_map_archive_"):
        Argoverse2(copy, "val", image_size=LOAD)


@pytest.fixture()
def copy(exported, tmp_path):
    root, _, summary = exported
    out = tmp_path / "copy"
    shutil.copytree(root, out)
    return out, [out / "val" / log for log in summary["logs"]["val"]]


def test_a_missing_image_inside_the_log_is_named_or_skipped(copy, caplog):
    root, logs = copy
    for cam in CAMERAS:  # later images of every camera: the second sweep now lies inside their time span
        folder = logs[0] / "sensors" / "cameras" / cam
        first = next(folder.glob("*.jpg"))
        shutil.copy(first, folder / f"{int(first.stem) + 200_000_000}.jpg")
    with pytest.raises(
        ValueError, match=rf"{logs[0].name} sweep \d+: no ring_front_center image within 25 ms"
    ):
        Argoverse2(root, "val", image_size=LOAD)
    with caplog.at_level("WARNING"):
        ds = Argoverse2(root, "val", image_size=LOAD, skip_missing=True)
    assert len(ds) == 2 and ds.dropped == {"outside_camera_time": 1, "no_image_within_25ms": 1}
    warned = [r.getMessage() for r in caplog.records if "dropped" in r.getMessage()]
    assert len(warned) == 2 and any("no_image_within_25ms" in w for w in warned)  # once per reason


def test_a_map_without_lanes_or_drivable_areas_is_an_error(copy):
    root, logs = copy
    path = next((logs[0] / "map").glob("*.json"))
    data = json.loads(path.read_text())
    for key, message in (
        ("lane_segments", "has no lane_segments"),
        ("drivable_areas", "drivable_areas is empty"),
    ):
        broken = {k: v for k, v in data.items() if k != key} if key == "lane_segments" else {**data, key: {}}
        path.write_text(json.dumps(broken))
        with pytest.raises(ValueError, match=f"{path.name} {message}|{path.name}: {message}"):
            Argoverse2(root, "val", image_size=LOAD, skip_missing=True)


def test_a_log_without_sensors_is_named_or_skipped_and_no_samples_is_an_error(copy):
    root, logs = copy
    shutil.rmtree(logs[0] / "sensors")
    with pytest.raises(ValueError, match=f"log {logs[0]} has no sensors/ folder"):
        Argoverse2(root, "val", image_size=LOAD)
    ds = Argoverse2(root, "val", image_size=LOAD, skip_missing=True)
    assert len(ds) == 1 and ds.dropped == {"no_sensors": 1, "outside_camera_time": 1}
    shutil.rmtree(logs[1] / "sensors" / "cameras" / "ring_rear_left")
    with pytest.raises(ValueError, match=r"Argoverse 2 val .*: no samples; every one was dropped"):
        Argoverse2(root, "val", image_size=LOAD, skip_missing=True)
    for log in logs:
        shutil.rmtree(log)
    with pytest.raises(ValueError, match="holds no log folders"):
        Argoverse2(root, "val", image_size=LOAD)


def _tilt_city(log, W):
    """Move a log's whole city by the tilted transform ``W`` (4, 4): every pose and every map point."""
    import pyarrow as pa
    import pyarrow.feather as feather

    from safemap_geo.data.real.argoverse2 import read_feather
    from safemap_geo.data.real.base import matrix_quaternion, pose_matrix

    path = log / "city_SE3_egovehicle.feather"
    cols = read_feather(path)
    q, t = ("qw", "qx", "qy", "qz"), ("tx_m", "ty_m", "tz_m")
    Ts = [W @ pose_matrix([cols[k][i] for k in q], [cols[k][i] for k in t]) for i in range(len(cols["tx_m"]))]
    new = {"timestamp_ns": cols["timestamp_ns"]}
    new.update({k: [matrix_quaternion(T)[j] for T in Ts] for j, k in enumerate(q)})
    new.update({k: [float(T[j, 3]) for T in Ts] for j, k in enumerate(t)})
    path.unlink()
    feather.write_feather(pa.table(new), str(path))
    m = next((log / "map").glob("*.json"))
    data = json.loads(m.read_text())
    points = [
        p
        for seg in data["lane_segments"].values()
        for side in ("left", "right")
        for p in seg[f"{side}_lane_boundary"]
    ]
    points += [p for pc in data["pedestrian_crossings"].values() for e in ("edge1", "edge2") for p in pc[e]]
    points += [p for da in data["drivable_areas"].values() for p in da["area_boundary"]]
    for p in points:
        p["x"], p["y"], p["z"] = (float(v) for v in (W @ [p["x"], p["y"], p.get("z", 0.0), 1.0])[:3])
    m.write_text(json.dumps(data))


def test_a_tilted_city_gives_the_same_gt_and_cameras(copy, exported):
    """Argoverse 2 poses tilt: with the whole city turned, tilted by about 3 degrees and lifted, the sweep's
    GT and ego_T_cam (the full 3-D pose) are what they were, so each GT point still projects into its
    pixel."""
    from kornia.geometry.conversions import axis_angle_to_rotation_matrix

    root, logs = copy
    W = np.eye(4)
    W[:3, :3] = axis_angle_to_rotation_matrix(torch.tensor([[0.04, -0.028, 0.3]], dtype=torch.float64))[
        0
    ].numpy()
    W[:3, 3] = [3.0, -2.0, 15.0]
    for log in logs:
        _tilt_city(log, W)
    tilted = Argoverse2(root, "val", image_size=LOAD)
    plain = Argoverse2(exported[0], "val", image_size=LOAD)
    for a, b in zip(tilted.samples, plain.samples):
        assert a["gt_labels"] == b["gt_labels"]
        for p, q in zip(a["gt_pts"], b["gt_pts"]):
            assert np.abs(np.asarray(p) - np.asarray(q)).max() < 1e-4
        for ca, cb in zip(a["cameras"], b["cameras"]):
            assert np.abs(np.asarray(ca["ego_T_cam"]) - np.asarray(cb["ego_T_cam"])).max() < 1e-9
