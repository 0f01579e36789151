import numpy as np
import pytest
import shapely
import torch
from shapely.geometry import LineString, Polygon

from safemap_geo.data import SynthRoad
from safemap_geo.data.synthroad.gt import extract_gt
from safemap_geo.data.synthroad.render import SceneRenderer, ground_homographies
from safemap_geo.data.synthroad.scene import SceneConfig, generate_scene
from safemap_geo.geometry import BevGrid, CameraRig
from safemap_geo.geometry.ipm import ground_homography
from safemap_geo.geometry.projection import project_points
from safemap_geo.models.targets import resample_polyline


@pytest.fixture(scope="module")
def rig_192x352():
    return CameraRig.nuscenes().resized(192, 352)


def test_ground_homographies_match_geometry(rig_192x352):
    renderer = SceneRenderer(rig_192x352)
    ours = renderer.H
    ref = ground_homography(rig_192x352, BevGrid((-60.0, 60.0), (-40.0, 40.0), 0.1)).numpy()
    ours_n = ours / ours[:, 2:3, 2:3]
    ref_n = ref / ref[:, 2:3, 2:3]
    np.testing.assert_allclose(ours_n, ref_n, rtol=1e-9, atol=1e-9)
    # a ground point: raster pixel -> H -> image pixel equals project_points
    xy = np.array([8.0, 1.5])
    col, row = (40.0 - xy[1]) / 0.1 - 0.5, (60.0 - xy[0]) / 0.1 - 0.5
    uvw = ours[0] @ np.array([col, row, 1.0])
    proj = project_points(torch.tensor([[xy[0], xy[1], 0.0]], dtype=torch.float64), rig_192x352)
    np.testing.assert_allclose(uvw[:2] / uvw[2], proj.uv[0, 0].numpy(), atol=1e-6)


def test_ground_homographies_shape():
    K = np.eye(3)[None].repeat(2, 0)
    T = np.eye(4)[None].repeat(2, 0)
    assert ground_homographies(K, T, (10.0, 5.0), 0.5).shape == (2, 3, 3)


def test_render_shapes_determinism_and_sizes(rig_192x352):
    scene = generate_scene(11)
    a = SceneRenderer(rig_192x352).render(scene)
    b = SceneRenderer(rig_192x352).render(scene)
    assert a.shape == (6, 192, 352, 3) and a.dtype == np.uint8
    np.testing.assert_array_equal(a, b)
    sky = a[:, :20].mean()
    assert 60 < sky < 250 and a.std() > 10  # a sky above and a structured picture
    small = SceneRenderer(CameraRig.nuscenes().resized(32, 64)).render(scene)
    assert small.shape == (6, 32, 64, 3)
    av2 = SceneRenderer(CameraRig.argoverse2().resized(64, 96)).render(scene)
    assert av2.shape == (7, 64, 96, 3)


def test_renderer_bad_input(rig_192x352):
    with pytest.raises(ValueError, match="rig"):
        SceneRenderer("nuscenes")
    with pytest.raises(ValueError, match="resolution"):
        SceneRenderer(rig_192x352, resolution=0.0)
    with pytest.raises(ValueError, match="texture_strength"):
        SceneRenderer(rig_192x352, texture_strength=float("nan"))
    low = CameraRig.from_yaws(["A"], [0.0], (32, 48), height=0.0)
    with pytest.raises(ValueError, match="above the ground"):
        SceneRenderer(low)


def test_occluders_hide_some_ground(rig_192x352):
    seed = next(s for s in range(50) if len(generate_scene(s).vehicles) >= 3)
    with_occ = SceneRenderer(rig_192x352).render(generate_scene(seed))
    without = SceneRenderer(rig_192x352).render(generate_scene(seed, SceneConfig(occluders=False)))
    changed = np.abs(with_occ.astype(int) - without.astype(int)).max(-1) > 40
    assert 0.005 < changed.mean() < 0.6  # occluders cover part of the pictures, not all of it


def _bright(images, uv, cam):
    """Mean grey level (0-255) at pixels (P, 2) of camera ``cam`` (bilinear)."""
    img = images[cam].astype(np.float64).mean(-1)
    u, v = uv[:, 0], uv[:, 1]
    u0, v0 = np.floor(u).astype(int), np.floor(v).astype(int)
    fu, fv = u - u0, v - v0
    u1, v1 = np.minimum(u0 + 1, img.shape[1] - 1), np.minimum(v0 + 1, img.shape[0] - 1)
    return (
        img[v0, u0] * (1 - fu) * (1 - fv)
        + img[v0, u1] * fu * (1 - fv)
        + img[v1, u0] * (1 - fu) * fv
        + img[v1, u1] * fu * fv
    )


def _visible(points_xy, rig, max_depth=20.0):
    pts = torch.tensor(np.concatenate([points_xy, np.zeros((len(points_xy), 1))], 1), dtype=torch.float64)
    proj = project_points(pts, rig)
    inside = proj.valid & (proj.depth < max_depth)
    inside &= (proj.uv[..., 0] >= 0) & (proj.uv[..., 0] <= rig.image_size[1] - 1.001)
    inside &= (proj.uv[..., 1] >= 0) & (proj.uv[..., 1] <= rig.image_size[0] - 1.001)
    return proj.uv.numpy(), inside.numpy()


def test_labels_are_where_the_pixels_are(rig_192x352):
    """GT dividers and crossings project onto markedly brighter pixels than the asphalt around them."""
    ds = SynthRoad("val", 12, seed=3, occluders=False, sensor_noise=0.0)
    mark_means, asphalt_means, n_cross = [], [], 0
    for i in range(len(ds)):
        images, gt_pts, gt_labels, scene = ds.render_uint8(i)
        marks = [
            resample_polyline(p, max(4, int(np.ceil(len(p) and LineString(p).length / 0.25))))
            for p, c in zip(gt_pts, gt_labels)
            if c in (0, 1)
        ]
        n_cross += int((gt_labels == 1).sum())
        if not marks:
            continue
        mark_xy = np.concatenate(marks)
        # asphalt: road points at least 1 m from every marking and 1.5 m inside the kerb
        paint = shapely.union_all(
            [LineString(p).buffer(1.0) for p in gt_pts if len(p) > 1]
            + [Polygon(c).buffer(1.0) for c in scene.crossings]
        )
        free = scene.road_area.buffer(-1.5).difference(paint)
        rng = np.random.default_rng(i)
        cand = rng.uniform([-20, -15], [20, 15], size=(3000, 2))
        asphalt_xy = cand[shapely.contains_xy(free, cand[:, 0], cand[:, 1])]
        if len(asphalt_xy) < 20:
            continue
        uv_m, ok_m = _visible(mark_xy, ds.rig)
        uv_a, ok_a = _visible(asphalt_xy, ds.rig)
        for cam in range(len(ds.rig)):
            if ok_m[cam].sum() >= 10 and ok_a[cam].sum() >= 10:
                mark_means.append(_bright(images, uv_m[cam][ok_m[cam]], cam).mean())
                asphalt_means.append(_bright(images, uv_a[cam][ok_a[cam]], cam).mean())
    mark_means, asphalt_means = np.array(mark_means), np.array(asphalt_means)
    assert len(mark_means) >= 10 and n_cross > 0
    diff = mark_means - asphalt_means
    # dashed dividers are paint only about a third of their length, so the mean over GT points is diluted
    assert diff.mean() > 25.0, (diff.mean(), diff)
    assert (diff > 5.0).mean() > 0.85, diff


def test_gt_is_unchanged_by_rendering_options():
    scene = generate_scene(5)
    pts, labels = extract_gt(scene)
    SceneRenderer(CameraRig.nuscenes().resized(48, 88), texture_strength=0.0, lighting_jitter=0.0).render(
        scene
    )
    pts2, labels2 = extract_gt(scene)
    assert np.array_equal(labels, labels2) and all(np.array_equal(a, b) for a, b in zip(pts, pts2))
