"""One validator per config value: every user of a configured image size applies the same rule."""

import pytest
from omegaconf import OmegaConf

from safemap_geo.data import SynthRoad
from safemap_geo.lit.builders import check_config
from safemap_geo.lit.factories import camera_rig


def test_every_configured_image_size_has_the_one_rule():
    """The run check, the rig factory and the data sets refuse the same sizes, naming their key."""
    with pytest.raises(ValueError, match=r"^data.image_size must be at least \[8, 8\]"):
        check_config(OmegaConf.create({"seed": 0, "data": {"image_size": [4, 64]}}))
    with pytest.raises(ValueError, match=r"^rig.image_size must be at least \[8, 8\]"):
        camera_rig("nuscenes", [4, 64])
    with pytest.raises(ValueError, match=r"^image_size must be at least \[8, 8\]"):
        SynthRoad("val", 1, image_size=(4, 64))
