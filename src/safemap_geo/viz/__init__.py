"""Matplotlib (Agg) pictures: camera mosaics (with projected map vectors) and BEV plots of map vectors."""

from safemap_geo.viz.bev import CLASS_COLOURS, CLASS_NAMES, plot_bev_vectors
from safemap_geo.viz.gallery import corruption_gallery, sample_gallery
from safemap_geo.viz.mosaic import camera_mosaic, mosaic_layout, project_polylines, to_hwc_uint8

__all__ = [
    "camera_mosaic",
    "mosaic_layout",
    "plot_bev_vectors",
    "project_polylines",
    "sample_gallery",
    "corruption_gallery",
    "to_hwc_uint8",
    "CLASS_COLOURS",
    "CLASS_NAMES",
]
