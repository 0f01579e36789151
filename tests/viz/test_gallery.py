import matplotlib.pyplot as plt
import numpy as np
import pytest
import torch

from safemap_geo.geometry import CameraRig
from safemap_geo.viz import corruption_gallery, sample_gallery


@pytest.fixture(scope="module")
def rig_24x40():
    return CameraRig.nuscenes().resized(24, 40)


def test_sample_gallery_writes_png(tmp_path, rig_24x40):
    samples = [
        {
            "images": torch.rand(6, 3, 24, 40),
            "gt_pts": [np.array([[0.0, 0.0], [10.0, 0.0]])],
            "gt_labels": torch.tensor([0]),
            "meta": {"split": "val", "index": i},
        }
        for i in range(2)
    ]
    fig = sample_gallery(samples, rig_24x40, tmp_path / "g.png", dpi=40)
    assert (tmp_path / "g.png").stat().st_size > 1000 and len(fig.axes) == 4
    plt.close(fig)
    with pytest.raises(ValueError, match="at least one"):
        sample_gallery([], rig_24x40)


def test_corruption_gallery_grid(tmp_path, rig_24x40):
    img = torch.rand(6, 3, 24, 40)
    mask = torch.ones(6, dtype=torch.bool)
    results = {(n, s): (img, mask) for n in ("fog", "snow") for s in ("easy", "hard")}
    fig = corruption_gallery(results, rig_24x40, clean=img, path=tmp_path / "c.png", dpi=40)
    titles = [ax.get_title() for ax in fig.axes]
    assert len(fig.axes) == 6 and "fog / hard" in titles and "clean" in titles
    assert (tmp_path / "c.png").exists()
    plt.close(fig)
    with pytest.raises(ValueError, match="empty"):
        corruption_gallery({}, rig_24x40)
