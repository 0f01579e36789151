import matplotlib.pyplot as plt
import numpy as np

from safemap_geo.viz.panorama import plot_panorama_points


def test_points_are_drawn_at_their_normalised_positions():
    pano = np.zeros((8, 40, 3))
    pts = np.array([[0.25, 0.5], [0.75, 0.1]])
    fig = plot_panorama_points(pano, [("CAM_A", 0.0, 0.5), ("CAM_B", 0.5, 1.0)], {"image": pts}, centre=0.5)
    ax = fig.axes[0]
    offsets = ax.collections[0].get_offsets()
    np.testing.assert_allclose(np.asarray(offsets), pts)
    assert [t.get_text() for t in ax.texts] == ["A", "B"]
    plt.close(fig)
