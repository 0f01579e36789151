import numpy as np
import pytest
import torch

from safemap_geo.geometry import CameraRig, project_points
from safemap_geo.models.pv_targets import (
    build_pv_targets,
    clip_segments_box,
    clip_segments_near,
    densify_segments,
    pv_line_masks,
)

# a forward camera 1.5 m above the ground at the ego origin: 64 x 128 images, f = 100, features at stride 4
IMAGE, FEATURE = (64, 128), (16, 32)
K = torch.tensor([[[100.0, 0.0, 61.5], [0.0, 100.0, 31.5], [0.0, 0.0, 1.0]]], dtype=torch.float64)
EGO_T_CAM = torch.eye(4, dtype=torch.float64)[None].clone()
EGO_T_CAM[0, :3, :3] = torch.tensor([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # OpenCV axes
EGO_T_CAM[0, 2, 3] = 1.5
# the column of the features that the ego x axis projects to: u = 61.5 -> (61.5 + 0.5) / 4 - 0.5 = 15
COL = 15


def _masks(polylines, labels, **kw):
    return pv_line_masks(polylines, labels, K, EGO_T_CAM, IMAGE, FEATURE, **kw)


def test_densify_segments_runs_through_the_vertices_in_short_parts():
    pts = [np.array([[0.0, 0.0], [3.5, 0.0], [3.5, 0.2]]), np.array([[1.0, 1.0], [1.0, 1.0]])]
    start, end, owner = densify_segments(pts, step=1.0)
    assert owner.tolist() == [0, 0, 0, 0, 0, 1]  # 4 parts of 0.875 m, 1 of 0.2 m; a zero-length edge
    assert np.linalg.norm(end - start, axis=1).max() <= 1.0
    assert np.allclose(start[1:5], end[:4]) and np.allclose(start[0], pts[0][0])
    assert np.allclose(end[3], pts[0][1]) and np.allclose(end[4], pts[0][2])
    assert np.allclose(start[5], end[5])
    with pytest.raises(ValueError, match="step must be > 0"):
        densify_segments(pts, step=0.0)
    assert len(densify_segments(pts)[2]) == 3  # no step: the edges
    with pytest.raises(ValueError, match="polyline 1 must have shape"):
        densify_segments([pts[0], np.zeros((1, 2))])


def test_clip_segments_box_keeps_the_part_inside():
    seg = np.array([[[-10.0, 1.0], [10.0, 1.0]], [[0.0, 5.0], [2.0, 7.0]], [[1.0, 1.0], [2.0, 2.0]]])
    out, keep = clip_segments_box(seg, (0.0, 0.0), (4.0, 3.0))
    assert keep.tolist() == [True, False, True]
    assert np.allclose(out[0], [[0.0, 1.0], [4.0, 1.0]]) and np.allclose(out[2], seg[2])


def test_clip_segments_near_moves_the_end_behind_onto_the_plane():
    start = torch.tensor([[0.0, 0.0, -1.0], [1.0, 2.0, 3.0], [0.0, 0.0, -2.0]])
    end = torch.tensor([[0.0, 2.0, 1.0], [1.0, 2.0, 5.0], [0.0, 0.0, -0.5]])
    a, b, keep = clip_segments_near(start, end, near=0.5)
    assert keep.tolist() == [True, True, False]
    assert torch.allclose(a[0], torch.tensor([0.0, 1.5, 0.5]))  # 3/4 of the way from z = -1 to z = 1
    assert torch.equal(b[0], end[0])
    assert torch.equal(a[1], start[1]) and torch.equal(b[1], end[1])


def test_a_line_ahead_on_the_ground_draws_the_image_column_it_projects_to():
    # x = 5 m: v = 31.5 + 100 * 1.5 / 5 = 61.5 -> feature row 15; x = 50 m: v = 34.5 -> row 8.25 -> 8
    m = _masks([np.array([[5.0, 0.0], [50.0, 0.0]])], [0])
    assert m.shape == (1, 3, *FEATURE) and m.dtype == np.float32
    assert m[0, 0, 8:16, COL].tolist() == [1.0] * 8
    assert m.sum() == 8
    wide = _masks([np.array([[5.0, 0.0], [50.0, 0.0]])], [0], thickness=3)
    assert wide[0, 0, 12, COL - 1 : COL + 2].tolist() == [1.0, 1.0, 1.0] and wide.sum() > m.sum()


def test_the_class_channel_is_the_label():
    m = _masks([np.array([[5.0, 0.0], [50.0, 0.0]]), np.array([[10.0, -3.0], [10.0, 3.0]])], [2, 1])
    assert m[0, 0].sum() == 0
    assert m[0, 2, 8:16, COL].all() and m[0, 2].sum() == 8
    # the crossing line at x = 10 m: v = 46.5 -> feature row 11.25 -> 11, along the row
    assert m[0, 1, 11].sum() >= 10 and m[0, 1].sum() == m[0, 1, 11].sum()


def test_a_polyline_behind_the_camera_draws_nothing():
    m = _masks([np.array([[-30.0, 0.0], [-5.0, 0.0]]), np.array([[-5.0, -10.0], [-5.0, 10.0]])], [0, 1])
    assert m.sum() == 0


def test_a_segment_through_the_camera_plane_is_clipped_not_projected_through_it():
    # from 20 m behind to 20 m ahead under the camera: only the part ahead is drawn, from the bottom row up to
    # x = 20 m (v = 39 -> row 9.4 -> 9); projected through the camera centre, the part behind would land
    # above the horizon (rows < 7.6)
    m = _masks([np.array([[-20.0, 0.0], [20.0, 0.0]])], [0])
    assert m[0, 0, 9:16, COL].tolist() == [1.0] * 7
    assert m[0, 0, :9].sum() == 0 and m.sum() == 7


def test_masks_agree_with_the_rig_projection_of_the_densified_points():
    rig = CameraRig.nuscenes((128, 352))
    poly = np.array([[-25.0, 6.0], [25.0, 6.0], [25.0, -6.0]])
    m = pv_line_masks([poly], [0], rig.intrinsics, rig.ego_T_cam, (128, 352), (8, 22))
    start, _, _ = densify_segments([poly], 0.25)
    dense = torch.from_numpy(np.concatenate([start, poly[-1:]]))
    proj = project_points(torch.cat([dense, torch.zeros(len(dense), 1, dtype=dense.dtype)], 1), rig)
    uv = (proj.uv + 0.5) * torch.tensor([22 / 352, 8 / 128], dtype=proj.uv.dtype) - 0.5  # pixel centres kept
    padded = np.pad(m[:, 0], ((0, 0), (1, 1), (1, 1)))  # padded[i, v + 1, u + 1] = m[i, 0, v, u]
    near_line, hits = np.zeros_like(padded, dtype=bool), 0
    for i in range(len(rig)):
        for u, v in uv[i][proj.valid[i]].round().long().tolist():
            # each projected point lies within a pixel of a drawn one (an 8-connected raster of the line)
            assert padded[i, v : v + 3, u : u + 3].any(), (i, u, v)
            near_line[i, v : v + 3, u : u + 3] = True
            hits += 1
    assert hits > 20
    assert not (padded.astype(bool) & ~near_line).any()  # and nothing is drawn away from them


def test_bad_inputs_are_named():
    line = [np.array([[5.0, 0.0], [50.0, 0.0]])]
    with pytest.raises(ValueError, match="intrinsics must be a tensor"):
        pv_line_masks(line, [0], K[0], EGO_T_CAM, IMAGE, FEATURE)
    with pytest.raises(ValueError, match="ego_T_cam contains NaN"):
        pv_line_masks(line, [0], K, EGO_T_CAM * float("nan"), IMAGE, FEATURE)
    with pytest.raises(ValueError, match="1 intrinsics but 2"):
        pv_line_masks(line, [0], K, EGO_T_CAM.expand(2, -1, -1), IMAGE, FEATURE)
    with pytest.raises(ValueError, match="thickness"):
        _masks(line, [0], thickness=0)
    with pytest.raises(ValueError, match="label 3"):
        _masks(line, [3])
    with pytest.raises(ValueError, match="feature_size must be positive"):
        pv_line_masks(line, [0], K, EGO_T_CAM, IMAGE, (0, 4))
    with pytest.raises(ValueError, match="polyline contains NaN or inf"):
        _masks([np.array([[5.0, np.nan], [50.0, 0.0]])], [0])


def test_build_pv_targets_stacks_the_samples():
    rig = CameraRig.nuscenes((64, 176))
    gt = [[np.array([[-20.0, 3.0], [20.0, 3.0]])], [], [np.array([[0.0, -4.0], [25.0, -5.0]])]]
    labels = [torch.tensor([0]), torch.zeros(0, dtype=torch.long), torch.tensor([2])]
    intr = rig.intrinsics[None].expand(3, -1, -1, -1).float()
    pose = rig.ego_T_cam[None].expand(3, -1, -1, -1).float()
    out = build_pv_targets(gt, labels, intr, pose, (64, 176), (4, 11))
    assert out.shape == (3, 6, 3, 4, 11) and out.dtype == torch.float32
    assert out[1].sum() == 0 and out[0, :, 0].sum() > 0 and out[2, :, 2].sum() > 0
    one = pv_line_masks(gt[2], [2], rig.intrinsics, rig.ego_T_cam, (64, 176), (4, 11))
    assert np.array_equal(out[2].numpy(), one)
    with pytest.raises(ValueError, match="3 samples of gt_pts, 3 of gt_labels, 2 of intrinsics"):
        build_pv_targets(gt, labels, intr[:2], pose[:2], (64, 176), (4, 11))
