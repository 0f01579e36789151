import pytest

from safemap_geo.geometry.bev_grid import BevGrid
from safemap_geo.lit.factories import bev_grid, camera_rig, nuscenes_rig


def test_nuscenes_rig_at_size():
    rig = nuscenes_rig([32, 64])
    assert rig.image_size == (32, 64)
    assert rig.names[0] == "CAM_FRONT" and len(rig) == 6


def test_camera_rig_subset_and_argoverse():
    rig = camera_rig("nuscenes", (16, 32), cameras=["CAM_BACK", "CAM_FRONT"])
    assert rig.names == ("CAM_BACK", "CAM_FRONT")
    assert len(camera_rig("argoverse2", (16, 32))) == 7


def test_bev_grid_from_lists_is_hashable():
    g = bev_grid([-30, 30], [-15, 15], 1.2)
    assert isinstance(g, BevGrid) and g.shape == (50, 25)
    assert hash(g) == hash(BevGrid((-30.0, 30.0), (-15.0, 15.0), 1.2))


@pytest.mark.parametrize(
    "kw,match",
    [
        ({"preset": "kitti"}, "rig.preset"),
        ({"image_size": [0, 4]}, "image_size"),
        ({"image_size": [4]}, "image_size"),
    ],
)
def test_bad_rig_values(kw, match):
    with pytest.raises(ValueError, match=match):
        camera_rig(**kw)
