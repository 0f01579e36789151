import matplotlib.pyplot as plt
import numpy as np
import pytest
import torch

from safemap_geo.viz import CLASS_COLOURS, plot_bev_vectors


def test_orientation_forward_up_left_on_the_left():
    ax = plot_bev_vectors([np.array([[0.0, 0.0], [10.0, 5.0]])], [0])
    left, right = ax.get_xlim()
    bottom, top = ax.get_ylim()
    assert left == 15.0 and right == -15.0 and bottom == -30.0 and top == 30.0
    line = ax.lines[0]
    np.testing.assert_allclose(line.get_xdata(), [0.0, 5.0])  # plotted x-axis is ego y
    np.testing.assert_allclose(line.get_ydata(), [0.0, 10.0])
    plt.close(ax.figure)


def test_class_colours_and_score_threshold():
    pts = torch.zeros(3, 20, 2)
    pts[:, :, 0] = torch.linspace(0, 10, 20)
    ax = plot_bev_vectors(
        pts, torch.tensor([0, 1, 2]), scores=torch.tensor([0.9, 0.2, 0.6]), score_threshold=0.5
    )
    drawn = [ln for ln in ax.lines if len(ln.get_xdata()) == 20]
    assert len(drawn) == 2
    assert drawn[0].get_color() == CLASS_COLOURS[0] and drawn[1].get_color() == CLASS_COLOURS[2]
    assert drawn[0].get_alpha() > drawn[1].get_alpha()
    plt.close(ax.figure)


def test_into_given_axes_and_errors():
    fig, ax = plt.subplots()
    assert plot_bev_vectors([], [], ax=ax, title="empty") is ax
    with pytest.raises(ValueError, match="labels"):
        plot_bev_vectors([np.zeros((2, 2))], [0, 1], ax=ax)
    with pytest.raises(ValueError, match=r"\[0, 2\]"):
        plot_bev_vectors([np.zeros((2, 2))], [5], ax=ax)
    with pytest.raises(ValueError, match="shape"):
        plot_bev_vectors([np.zeros((2, 3))], [0], ax=ax)
    plt.close(fig)
