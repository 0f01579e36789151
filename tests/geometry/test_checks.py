import pytest

from safemap_geo.geometry import BevGrid, check_rig_grid
from safemap_geo.geometry.rig import CameraRig


def test_check_rig_grid_passes_the_right_types_and_names_the_wrong_one():
    grid = BevGrid()
    check_rig_grid(grid=grid)
    check_rig_grid(CameraRig.nuscenes(), grid, owner="f")
    with pytest.raises(ValueError, match=r"^f: rig must be a CameraRig, got dict$"):
        check_rig_grid({}, grid, owner="f")
    with pytest.raises(ValueError, match=r"^grid must be a BevGrid, got NoneType$"):
        check_rig_grid(grid=None)
    with pytest.raises(ValueError, match="rig must be a CameraRig, got NoneType"):
        check_rig_grid(None)
