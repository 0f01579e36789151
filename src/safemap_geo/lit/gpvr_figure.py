"""G-PVR's reference points (image-space vs ray-space Gaussian) drawn over the panorama of a missing camera.

The samplers are the ones SafeMap builds (seeded, deterministic); the panorama is a rendered SynthRoad
validation sample with every other camera available (``python -m safemap_geo.cli.gpvr_figure``).
"""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib.pyplot as plt

from safemap_geo.data import DEFAULT_IMAGE_SIZE, SynthRoad
from safemap_geo.models.panorama import build_panorama, panorama_layout
from safemap_geo.models.safemap import pv_feature_size
from safemap_geo.models.samplers import ImageSampler, RaySampler
from safemap_geo.viz.panorama import plot_panorama_points

__all__ = ["reference_point_figure"]


def _segments(layout, names: Sequence[str]) -> list[tuple[str, float, float]]:
    """(camera name, start, end) runs of the layout's columns as fractions of the panorama width."""
    cam = layout.camera.tolist()
    t, out, start = len(cam), [], 0
    for i in range(1, t + 1):
        if i == t or cam[i] != cam[start]:
            out.append((names[cam[start]], start / t, i / t))
            start = i
    return out


def reference_point_figure(
    missing: str = "CAM_FRONT",
    image_size=DEFAULT_IMAGE_SIZE,
    stride: int = 16,
    num_points: int = 8,
    sigma: float = 3.0,
    sigma_deg: float | None = None,
    seed: int = 0,
):
    """The figure: one panorama, image sampler points (red) and ray sampler points (blue).

    Args:
        missing: the missing camera (nuScenes names).
        image_size: (H, W) of the rendered images; PV features are (H / stride, W / stride).
        num_points: reference points per query; sigma: image sampler std (feature columns);
        sigma_deg: ray sampler azimuth std (deg; None = half the missing camera's hfov); seed: sampler seed.
    """
    ds = SynthRoad("val", 1, seed=seed, image_size=tuple(image_size))
    rig, images = ds.rig, ds[0]["images"]
    h, w = pv_feature_size(rig.image_size, stride)
    m = rig.index(missing)
    available = [n for n in rig.names if n != missing]
    layout = panorama_layout(rig, missing, available, w)
    layout_img = panorama_layout(rig, missing, available, rig.image_size[1])
    pano = build_panorama(images[None], layout_img.flat_index()[None])[0].permute(1, 2, 0).numpy()
    q = h * w
    points = {
        f"image (sigma = {sigma:g} columns)": ImageSampler(q, num_points, sigma=sigma, seed=seed)(
            layout, h
        ).numpy(),
        "ray (sigma = " + ("hfov/2" if sigma_deg is None else f"{sigma_deg:g} deg") + ")": RaySampler(
            rig, q, num_points, sigma_deg=sigma_deg, seed=seed
        )(layout, h).numpy(),
    }
    fig, ax = plt.subplots(figsize=(12, 2.4))
    plot_panorama_points(
        pano,
        _segments(layout, rig.names),
        points,
        centre=layout.centre / layout.total_width,
        title=f"G-PVR reference points for missing {rig.names[m]}",
        ax=ax,
    )
    fig.tight_layout()
    return fig
