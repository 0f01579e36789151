"""Matplotlib (Agg) pictures: camera mosaics and BEV plots of map vectors."""

from safemap_geo.viz.bev import CLASS_COLOURS, CLASS_NAMES, plot_bev_vectors
from safemap_geo.viz.gallery import corruption_gallery, sample_gallery
from safemap_geo.viz.mosaic import camera_mosaic, mosaic_layout, to_hwc_uint8

__all__ = [
    "camera_mosaic",
    "mosaic_layout",
    "plot_bev_vectors",
    "sample_gallery",
    "corruption_gallery",
    "to_hwc_uint8",
    "CLASS_COLOURS",
    "CLASS_NAMES",
]
