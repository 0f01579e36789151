"""Tests of safemap_geo.models.panorama."""

from __future__ import annotations

import pytest
import torch

from safemap_geo.geometry import CameraRig
from safemap_geo.models.panorama import build_panorama, panorama_index, panorama_layout


def _others(rig: CameraRig, *missing: str) -> list[str]:
    return [n for n in rig.names if n not in missing]


def _blocks(rig: CameraRig, lay) -> list[str]:
    """Camera names of the panorama's runs of equal camera, left to right."""
    cams = lay.camera.tolist()
    out = [cams[0]]
    for c in cams[1:]:
        if c != out[-1]:
            out.append(c)
    return [rig.names[c] for c in out]


def test_front_missing_neighbours_at_centre_and_back_split():
    rig = CameraRig.nuscenes()
    w = 4
    lay = panorama_layout(rig, "CAM_FRONT", _others(rig, "CAM_FRONT"), w)
    assert lay.total_width == 5 * w and lay.centre == 10 == 5 * w // 2
    # left neighbour ends just left of the centre with its last (inner, right) column ...
    assert (
        rig.names[int(lay.camera[lay.centre - 1])] == "CAM_FRONT_LEFT"
        and int(lay.column[lay.centre - 1]) == w - 1
    )
    # ... the right neighbour starts at the centre with its first (inner, left) column
    assert rig.names[int(lay.camera[lay.centre])] == "CAM_FRONT_RIGHT" and int(lay.column[lay.centre]) == 0
    # outwards in ring order; the opposite camera (odd N_a) is cut at the border, halves at both ends
    assert _blocks(rig, lay) == [
        "CAM_BACK",
        "CAM_BACK_LEFT",
        "CAM_FRONT_LEFT",
        "CAM_FRONT_RIGHT",
        "CAM_BACK_RIGHT",
        "CAM_BACK",
    ]
    back = rig.index("CAM_BACK")
    assert lay.column[:2].tolist() == [2, 3] and lay.column[-2:].tolist() == [0, 1]
    # every available camera column appears exactly once
    flat = lay.flat_index()
    assert sorted(flat.tolist()) == sorted(
        c * w + j for c in range(6) if c != rig.index("CAM_FRONT") for j in range(w)
    )
    assert int((lay.camera == back).sum()) == w


def test_even_number_of_views_has_whole_cameras():
    rig = CameraRig.nuscenes()
    lay = panorama_layout(rig, "CAM_FRONT", _others(rig, "CAM_FRONT", "CAM_BACK"), 3)
    assert _blocks(rig, lay) == ["CAM_BACK_LEFT", "CAM_FRONT_LEFT", "CAM_FRONT_RIGHT", "CAM_BACK_RIGHT"]
    assert lay.column.tolist() == [0, 1, 2] * 4


def test_missing_neighbour_is_replaced_by_the_next_on_that_side():
    rig = CameraRig.nuscenes()
    lay = panorama_layout(rig, "CAM_FRONT", _others(rig, "CAM_FRONT", "CAM_FRONT_LEFT"), 2)
    assert rig.names[int(lay.camera[lay.centre - 1])] == "CAM_BACK_LEFT"
    assert rig.names[int(lay.camera[lay.centre])] == "CAM_FRONT_RIGHT"
    assert lay.ring[0] == rig.index("CAM_FRONT_RIGHT") and lay.ring[-1] == rig.index("CAM_BACK_LEFT")


def test_world_abutting_edges_abut():
    # a synthetic ring: at every camera change a camera's right edge is followed by its ring neighbour's
    # left edge, the neighbour in the ring of the available cameras (across the seam: across the missing one)
    rig = CameraRig.from_yaws(["a", "b", "c", "d"], [0.0, 90.0, 180.0, -90.0], (8, 16))
    available = rig.subset(["b", "c", "d"])
    lay = panorama_layout(rig, "a", ["b", "c", "d"], 4)
    cams, cols = lay.camera.tolist(), lay.column.tolist()
    changes = 0
    for p in range(len(cams) - 1):
        if cams[p] != cams[p + 1]:
            changes += 1
            assert cols[p] == 3 and cols[p + 1] == 0
            left, _ = available.neighbours(rig.names[cams[p + 1]])
            assert rig.names[cams[p]] == left
    assert changes == 3  # c is cut at the border: c | b | d | c


def test_single_available_camera_wraps_around():
    rig = CameraRig.from_yaws(["a", "b"], [0.0, 180.0], (8, 16))
    lay = panorama_layout(rig, "a", ["b"], 5)
    assert lay.centre == 2
    assert lay.column.tolist() == [3, 4, 0, 1, 2]


def test_to_panorama_x_matches_column_map():
    rig = CameraRig.nuscenes()
    w = 6
    lay = panorama_layout(rig, "CAM_BACK", _others(rig, "CAM_BACK"), w)
    cams = lay.camera
    frac = (lay.column.double() + 0.5) / w  # the centre of every source column
    x = lay.to_panorama_x(cams, frac)
    expected = (torch.arange(lay.total_width, dtype=torch.float64) + 0.5) / lay.total_width
    assert torch.allclose(x, expected)
    with pytest.raises(ValueError, match="not in the panorama"):
        lay.to_panorama_x(torch.tensor([rig.index("CAM_BACK")]), torch.tensor([0.5]))


def test_build_panorama_gathers_columns_and_gradients():
    rig = CameraRig.nuscenes()
    b, n, c, h, w = 2, 6, 3, 2, 4
    pv = torch.randn(b, n, c, h, w, requires_grad=True)
    lays = [
        panorama_layout(rig, "CAM_FRONT", _others(rig, "CAM_FRONT"), w),
        panorama_layout(rig, "CAM_BACK_LEFT", _others(rig, "CAM_BACK_LEFT"), w),
    ]
    pano = build_panorama(pv, panorama_index(lays))
    assert pano.shape == (2, c, h, 5 * w)
    for j, lay in enumerate(lays):
        for p in (0, 7, 19):
            assert torch.equal(pano[j, :, :, p], pv[j, int(lay.camera[p]), :, :, int(lay.column[p])])
    pano.sum().backward()
    # the missing camera's features are never read
    assert pv.grad[0, rig.index("CAM_FRONT")].abs().sum() == 0
    assert pv.grad[1, rig.index("CAM_BACK_LEFT")].abs().sum() == 0
    assert (pv.grad[0, rig.index("CAM_BACK")] == 1).all()


def test_errors_name_the_problem():
    rig = CameraRig.nuscenes()
    with pytest.raises(ValueError, match="unknown camera"):
        panorama_layout(rig, "CAM_TOP", _others(rig), 4)
    with pytest.raises(ValueError, match="listed as available"):
        panorama_layout(rig, "CAM_FRONT", list(rig.names), 4)
    with pytest.raises(ValueError, match="no available camera"):
        panorama_layout(rig, "CAM_FRONT", [], 4)
    with pytest.raises(ValueError, match="width"):
        panorama_layout(rig, "CAM_FRONT", _others(rig, "CAM_FRONT"), 0)
    with pytest.raises(ValueError, match="shape"):
        build_panorama(torch.zeros(1, 6, 2, 2), torch.zeros(1, 3, dtype=torch.long))
    with pytest.raises(ValueError, match="out of range"):
        build_panorama(torch.zeros(1, 6, 2, 2, 2), torch.full((1, 3), 12, dtype=torch.long))
    lays = [
        panorama_layout(rig, "CAM_FRONT", _others(rig, "CAM_FRONT"), 4),
        panorama_layout(rig, "CAM_FRONT", _others(rig, "CAM_FRONT", "CAM_BACK"), 4),
    ]
    with pytest.raises(ValueError, match="one panorama width"):
        panorama_index(lays)
