import pytest
import torch

from safemap_geo.geometry import BevGrid, check_image_size, check_rig_grid, check_view_mask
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


def test_check_view_mask_returns_the_mask_and_names_each_problem():
    assert check_view_mask(None, 2, 3).tolist() == [[True] * 3] * 2
    mask = torch.tensor([[True, False, False], [False, False, True]])
    assert torch.equal(check_view_mask(mask, 2, 3, "cpu"), mask)
    with pytest.raises(ValueError, match=r"bool tensor of shape \(2, 3\).*got torch.float32"):
        check_view_mask(mask.float(), 2, 3)
    with pytest.raises(ValueError, match=r"bool tensor .* got list"):
        check_view_mask([[True] * 3] * 2, 2, 3)
    with pytest.raises(ValueError, match=r"shape \(B, N\) = \(2, 3\), got \(2, 2\)"):
        check_view_mask(mask[:, :2], 2, 3)
    mask[1] = False
    with pytest.raises(ValueError, match="all views missing in sample 1: every sample needs at least one"):
        check_view_mask(mask, 2, 3)
    assert not check_view_mask(mask, 2, 3, need_view=False)[1].any()  # a lift may see no camera


def test_check_image_size_is_two_whole_numbers_of_at_least_8():
    assert check_image_size([128, 352]) == (128, 352) and check_image_size((8.0, 9)) == (8, 9)
    assert check_image_size(None) is None
    for bad in ([128], [1, 2, 3], "ab", 5, [8.5, 16], [True, 16]):
        with pytest.raises(ValueError, match=r"^data.image_size must be \[H, W\], two whole numbers"):
            check_image_size(bad, "data.image_size")
    with pytest.raises(ValueError, match=r"^rig.image_size must be at least \[8, 8\], got \[4, 64\]$"):
        check_image_size([4, 64], "rig.image_size")
