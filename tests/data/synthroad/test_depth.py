import numpy as np
import pytest
import torch

from safemap_geo.data import SynthRoad
from safemap_geo.data.batching import collate_samples
from safemap_geo.data.depth_targets import DEPTH_STRIDE, MAX_DEPTH, min_pool_depth, to_target
from safemap_geo.data.synthroad.depth import pool_face_depth
from safemap_geo.data.synthroad.occluders import FaceSet, draw_faces
from safemap_geo.data.synthroad.render import SceneRenderer
from safemap_geo.data.synthroad.scene import SceneConfig, generate_scene
from safemap_geo.geometry import BevGrid, CameraRig
from safemap_geo.geometry.ipm import ground_homography


@pytest.fixture(scope="module")
def rig():
    return CameraRig.from_yaws(["front", "left"], [0.0, 90.0], (48, 64), pitch_deg=5.0)


def _faceset(quads, normals, centres):
    f = len(quads)
    return FaceSet(
        faces=np.asarray(quads, float),
        normals=np.asarray(normals, float),
        colours=np.full((f, 3), 100.0),
        obj=np.arange(f),
        centres=np.asarray(centres, float),
        layer=np.ones(f, int),
        two_sided=np.ones(f, bool),
    )


def _ray_plane_depth(rig, cam, u, v, point, normal):
    """Camera z of the intersection of pixel (u, v)'s ray with a plane (ego frame), solved in the ego
    frame."""
    K = rig.intrinsics[cam].double().numpy()
    T = rig.ego_T_cam[cam].double().numpy()
    d = T[:3, :3] @ np.linalg.solve(K, [u, v, 1.0])  # ego direction of the ray whose camera z is 1
    c = T[:3, 3]
    return float(np.dot(np.asarray(point) - c, normal) / np.dot(d, normal))


def test_ground_depth_is_analytic_and_sky_is_zero(rig):
    scene = generate_scene(3, SceneConfig(occluders=False))
    images, depth = SceneRenderer(rig).render_views(scene, depth_stride=1)
    assert depth.shape == (2, 48, 64) and depth.dtype == np.float16
    # a ground pixel: the inverse ground homography gives its ego point; its camera z is the depth
    grid = BevGrid((-60.0, 60.0), (-40.0, 40.0), 0.1)
    H = ground_homography(rig, grid).double().numpy()
    T = rig.cam_T_ego.double().numpy()
    for cam, (u, v) in ((0, (20, 40)), (1, (50, 30))):
        col, row, s = np.linalg.solve(H[cam], [u, v, 1.0])
        x, y = 60.0 - (row / s + 0.5) * 0.1, 40.0 - (col / s + 0.5) * 0.1
        expected = (T[cam] @ [x, y, 0.0, 1.0])[2]
        assert float(depth[cam, v, u]) == pytest.approx(expected, rel=2e-3)
    assert (depth[:, 0] == 0).all()  # the top row looks at the sky (pitch 5 degrees, level horizon)
    assert (depth[:, -1] > 0).all()


def test_face_in_front_gives_its_plane_depth(rig):
    # an oblique wall in front of the front camera, and a nearer square in front of part of it
    wall = [[12.0, -6.0, 0.0], [8.0, 6.0, 0.0], [8.0, 6.0, 6.0], [12.0, -6.0, 6.0]]
    n_wall = np.array([3.0, 1.0, 0.0]) / np.sqrt(10.0)
    near = [[5.0, -0.5, 1.0], [5.0, 0.5, 1.0], [5.0, 0.5, 2.0], [5.0, -0.5, 2.0]]
    fs = _faceset([wall, near], [n_wall, [1.0, 0.0, 0.0]], [[10.0, 0.0, 3.0], [5.0, 0.0, 1.5]])
    K = rig.intrinsics[0].double().numpy()
    T = rig.cam_T_ego[0].double().numpy()
    image = np.zeros((48, 64, 3), np.uint8)
    ids = np.zeros((48, 64), np.int32)
    draw_faces(image, fs, K, T, ids=ids)
    depth = pool_face_depth(np.full((48, 64), np.inf, np.float32), ids, fs, K, T, stride=1)
    assert (ids == 1).sum() > 50 and (ids == 2).sum() > 10
    v, u = np.argwhere(ids == 1)[0]
    assert depth[v, u] == pytest.approx(_ray_plane_depth(rig, 0, u, v, wall[0], n_wall), rel=1e-5)
    v, u = np.argwhere(ids == 2)[len(np.argwhere(ids == 2)) // 2]
    assert depth[v, u] == pytest.approx(_ray_plane_depth(rig, 0, u, v, near[0], [1.0, 0.0, 0.0]), rel=1e-5)
    assert depth[ids == 2].max() < depth[ids == 1].min()  # the nearer face won where drawn
    assert np.isinf(depth[ids == 0]).all()


def test_occluders_are_nearer_than_the_ground_and_pooling(rig):
    seed = next(s for s in range(50) if len(generate_scene(s).vehicles) >= 3)
    r = SceneRenderer(CameraRig.nuscenes().resized(64, 176))
    _, with_occ = r.render_views(generate_scene(seed), depth_stride=1)
    images, ground = r.render_views(generate_scene(seed, SceneConfig(occluders=False)), depth_stride=1)
    np.testing.assert_array_equal(images, r.render(generate_scene(seed, SceneConfig(occluders=False))))
    on_ground = ground > 0
    w, g = with_occ.astype(np.float32), ground.astype(np.float32)
    assert (w[on_ground] <= g[on_ground]).all()  # every occluder stands on or above the ground
    assert 0.005 < (w[on_ground] < 0.95 * g[on_ground]).mean() < 0.6
    pooled = r.render_views(generate_scene(seed), depth_stride=8)[1].astype(np.float32)
    assert pooled.shape == (6, 8, 22)
    exact = to_target(min_pool_depth(with_occ.astype(np.float32), 8)).astype(np.float32)
    ground8 = to_target(min_pool_depth(ground.astype(np.float32), 8)).astype(np.float32)
    # faces read on a 2-pixel lattice: never nearer than the full-resolution minimum, never farther than
    # the ground alone, and equal to the full-resolution minimum on most patches
    # (a patch where only a sliver of a face shows in the sky may miss it)
    both = (pooled > 0) & (exact > 0)
    assert (pooled[both] >= exact[both] * 0.999).all() and ((pooled == 0) & (exact > 0)).mean() < 0.02
    assert (pooled[ground8 > 0] <= ground8[ground8 > 0]).all() and (pooled < ground8 * 0.95).any()
    assert np.isclose(pooled, exact, rtol=1e-3).mean() > 0.95


def test_min_pool_depth_takes_the_nearest_valid():
    d = np.zeros((1, 3, 5), np.float32)
    d[0, 0, 0], d[0, 1, 1], d[0, 2, 4] = 7.0, 3.0, 9.0
    out = min_pool_depth(d, 2)
    assert out.shape == (1, 2, 3) and out.dtype == np.float32
    target = to_target(out)
    assert target.dtype == np.float16
    np.testing.assert_array_equal(target[0], [[3.0, 0.0, 0.0], [0.0, 0.0, 9.0]])
    assert to_target(min_pool_depth(np.full((1, 2, 2), 1e7, np.float32), 2))[0, 0, 0] == MAX_DEPTH
    with pytest.raises(ValueError, match="stride"):
        min_pool_depth(d, 0)
    with pytest.raises(ValueError, match="depth"):
        min_pool_depth(d[0], 2)


def test_dataset_items_carry_depth_through_cache_and_collate(tmp_path):
    ds = SynthRoad("train", 2, image_size=(32, 64), cache_dir=tmp_path)
    a = ds[1]
    assert (
        a["depth"].shape == (6, 32 // DEPTH_STRIDE, 64 // DEPTH_STRIDE) and a["depth"].dtype == torch.float16
    )
    hit = ds.cache.load("train", 1)
    assert hit is not None and np.array_equal(hit.depth, a["depth"].numpy())
    b = SynthRoad("train", 2, image_size=(32, 64), cache_dir=tmp_path)[1]  # read back from the cache
    assert torch.equal(a["depth"], b["depth"]) and torch.equal(a["images"], b["images"])
    batch = collate_samples([a, ds[0]])
    assert batch["depth"].shape == (2, 6, 4, 8)
    no_depth = {k: v for k, v in a.items() if k != "depth"}
    with pytest.raises(ValueError, match="depth"):
        collate_samples([a, no_depth])
    assert "depth" not in collate_samples([no_depth])
