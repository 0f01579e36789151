import numpy as np
import pytest
from shapely.geometry import LinearRing, LineString, Polygon, box

from safemap_geo.data.synthroad.gt import WINDOW, clip_polyline, extract_gt, polygon_rings
from safemap_geo.data.synthroad.scene import generate_scene
from safemap_geo.models.targets import is_closed


def test_gt_inside_window_with_valid_classes_and_sizes():
    (x0, x1), (y0, y1) = WINDOW
    counts = []
    for seed in range(40):
        pts, labels = extract_gt(generate_scene(seed))
        assert labels.dtype == np.int64 and len(pts) == len(labels)
        assert set(labels.tolist()) <= {0, 1, 2}
        counts.append(len(pts))
        for p, c in zip(pts, labels):
            assert p.dtype == np.float32 and p.ndim == 2 and p.shape[1] == 2
            assert (p[:, 0] >= x0 - 1e-4).all() and (p[:, 0] <= x1 + 1e-4).all()
            assert (p[:, 1] >= y0 - 1e-4).all() and (p[:, 1] <= y1 + 1e-4).all()
            assert LineString(p).length >= 1.0 - 1e-4
            if c == 1:  # crossings: closed, counter-clockwise rings
                assert is_closed(p) and LinearRing(p).is_ccw
            else:
                assert not is_closed(p)
    assert 1 <= min(counts) and max(counts) <= 40 and 4 <= np.mean(counts) <= 20


def test_every_class_occurs():
    seen = set()
    for seed in range(30):
        seen |= set(extract_gt(generate_scene(seed))[1].tolist())
    assert seen == {0, 1, 2}


def test_divider_leaving_and_reentering_is_split():
    line = np.array([[-20.0, 0.0], [0.0, 25.0], [20.0, 0.0]])  # leaves through y = 15 and comes back
    pieces = clip_polyline(line, WINDOW)
    assert len(pieces) == 2
    for p in pieces:
        assert p[:, 1].max() <= 15.0 + 1e-9


def test_boundary_is_clipped_contour_exterior_clockwise():
    road = box(-100.0, -5.0, 100.0, 5.0)
    lines = polygon_rings(road, WINDOW)
    assert len(lines) == 2  # the two kerbs, the window edges are not boundaries
    ys = sorted(float(np.mean(p[:, 1])) for p in lines)
    np.testing.assert_allclose(ys, [-5.0, 5.0])
    for p in lines:
        assert np.isclose(LineString(p).length, 60.0)
    # clockwise exterior: the left kerb (y = +5) runs forward (+x), as MapTR orients it
    left = next(p for p in lines if p[0, 1] > 0)
    assert left[-1, 0] > left[0, 0]


def test_boundary_with_hole_gives_interior_ring():
    area = Polygon(box(-100, -100, 100, 100).exterior.coords, [box(-5, -5, 5, 5).exterior.coords])
    lines = polygon_rings(area, WINDOW)
    assert len(lines) == 1 and is_closed(lines[0]) and LinearRing(lines[0]).is_ccw


def test_bad_window():
    with pytest.raises(ValueError, match="window"):
        clip_polyline(np.zeros((2, 2)), ((1.0, 0.0), (0.0, 1.0)))
