import matplotlib.pyplot as plt
import numpy as np
import pytest
import torch

from safemap_geo.geometry import CameraRig
from safemap_geo.viz import camera_mosaic, mosaic_layout, to_hwc_uint8


def test_nuscenes_surround_layout():
    rig = CameraRig.nuscenes()
    grid = [[rig.names[i] for i in row] for row in mosaic_layout(rig)]
    assert grid == [
        ["CAM_FRONT_LEFT", "CAM_FRONT", "CAM_FRONT_RIGHT"],
        ["CAM_BACK_LEFT", "CAM_BACK", "CAM_BACK_RIGHT"],
    ]
    ring = mosaic_layout(rig, "ring")
    assert [rig.names[i] for i in ring[0]] == list(rig.ring_order())


def test_other_rigs_place_every_camera_once():
    rig = CameraRig.argoverse2()
    cells = [i for row in mosaic_layout(rig) for i in row if i is not None]
    assert sorted(cells) == list(range(7))
    with pytest.raises(ValueError, match="layout"):
        mosaic_layout(rig, "grid3")


def test_camera_mosaic_marks_missing_views():
    rig = CameraRig.nuscenes().resized(24, 40)
    images = torch.rand(6, 3, 24, 40)
    mask = torch.tensor([True, True, False, True, True, True])
    ax = camera_mosaic(images, rig, view_mask=mask)
    texts = [t.get_text() for t in ax.texts]
    assert texts.count("MISSING") == 1 and "CAM_FRONT_LEFT" in texts
    canvas = ax.images[0].get_array()
    assert canvas.shape == (2 * 24 + 4, 3 * 40 + 8, 3)
    assert canvas[:24, :40].max() == 0  # CAM_FRONT_LEFT (index 2) is black, top-left tile
    plt.close(ax.figure)
    with pytest.raises(ValueError, match="views"):
        camera_mosaic(images[:5], rig)


def test_to_hwc_uint8():
    x = to_hwc_uint8(torch.ones(2, 3, 4, 5))
    assert x.shape == (2, 4, 5, 3) and x.dtype == np.uint8 and x.max() == 255
    y = to_hwc_uint8(np.zeros((2, 4, 5, 3), np.uint8))
    assert y.shape == (2, 4, 5, 3)
    with pytest.raises(ValueError):
        to_hwc_uint8(np.zeros((4, 5, 3)))


def test_project_polylines_cuts_lines_to_what_each_camera_sees():
    from safemap_geo.viz import project_polylines

    rig = CameraRig.nuscenes().resized(90, 160)
    front, back = rig.index("CAM_FRONT"), rig.index("CAM_BACK")
    # a line straight ahead along the ego axis, from behind the car to 30 m ahead
    runs = project_polylines([np.array([[-20.0, 0.0], [30.0, 0.0]])], rig, step=0.5)
    ((k, uv),) = runs[front]
    assert k == 0 and len(uv) >= 2
    cx = float(rig.intrinsics[front, 0, 2])
    assert np.allclose(
        uv[:, 0], cx, atol=1.5
    )  # on the image's vertical centre line (camera ~on the ego axis)
    assert np.all(np.diff(uv[:, 1]) < 0)  # farther away = higher in the image
    assert uv[:, 1].max() < 90 - 0.5 and uv[:, 1].min() >= -0.5
    assert len(runs[back]) == 1  # the part behind the car, in the back camera only
    side = [rig.index(n) for n in ("CAM_FRONT_LEFT", "CAM_FRONT_RIGHT", "CAM_BACK_LEFT", "CAM_BACK_RIGHT")]
    assert all(len(uv) < 0.5 * len(runs[front][0][1]) for n in side for _, uv in runs[n])
    # the same line 2 m up is seen above the ground line
    up = project_polylines([np.array([[10.0, 0.0], [20.0, 0.0]])], rig, height=2.0)[front][0][1]
    ground = project_polylines([np.array([[10.0, 0.0], [20.0, 0.0]])], rig)[front][0][1]
    assert up[:, 1].mean() < ground[:, 1].mean()
    assert project_polylines([], rig) == [[] for _ in rig.names]
    with pytest.raises(ValueError, match="instance 0"):
        project_polylines([np.zeros((1, 2))], rig)
    with pytest.raises(ValueError, match="NaN"):
        project_polylines([np.array([[0.0, 0.0], [np.nan, 1.0]])], rig)
    with pytest.raises(ValueError, match="step"):
        project_polylines([np.zeros((2, 2))], rig, step=0.0)


def test_camera_mosaic_draws_projected_vectors_in_available_views_only():
    rig = CameraRig.nuscenes().resized(24, 40)
    images = torch.rand(6, 3, 24, 40)
    line = [np.array([[3.0, 0.0], [30.0, 0.0]])]
    ax = camera_mosaic(images, rig, vectors=(line, [0]))
    assert len(ax.lines) == 1  # the front camera only
    x, y = ax.lines[0].get_data()
    assert np.all((x >= 40 + 4 - 0.5) & (x < 80 + 4)) and np.all(
        y < 24
    )  # inside the CAM_FRONT tile (top middle)
    assert ax.get_xlim() == (-0.5, 3 * 40 + 8 - 0.5)
    plt.close(ax.figure)
    mask = torch.tensor([r != "CAM_FRONT" for r in rig.names])
    ax = camera_mosaic(images, rig, view_mask=mask, vectors=(line, [0]))
    assert len(ax.lines) == 0  # nothing drawn on a missing view
    plt.close(ax.figure)
    with pytest.raises(ValueError, match="labels"):
        camera_mosaic(images, rig, vectors=(line, [0, 1]))
