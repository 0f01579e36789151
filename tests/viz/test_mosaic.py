import matplotlib.pyplot as plt
import numpy as np
import pytest
import torch

from safemap_geo.geometry import CameraRig
from safemap_geo.viz import camera_mosaic, mosaic_layout, to_hwc_uint8


def test_nuscenes_surround_layout():
    rig = CameraRig.nuscenes()
    grid = [[rig.names[i] for i in row] for row in mosaic_layout(rig)]
    assert grid == [["CAM_FRONT_LEFT", "CAM_FRONT", "CAM_FRONT_RIGHT"], ["CAM_BACK_LEFT", "CAM_BACK", "CAM_BACK_RIGHT"]]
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
