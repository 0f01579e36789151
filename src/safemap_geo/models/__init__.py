"""Networks on tensors: backbone, BEV encoder, map decoder, matching and losses (MapTR-style baseline).

Public API (docs/ARCHITECTURE.md, ``models``):

- :class:`MapTRLite` ``(rig, grid, ...)``: ``extract_pv``, ``pv_to_bev``, ``decode``, ``forward(images,
  view_mask=None) -> dict``; :func:`validate_inputs`.
- :class:`HungarianMatcher`, :class:`MapCriterion` ``(outputs, targets) -> dict of weighted losses``;
  :func:`build_targets` ``(gt_pts, gt_labels, grid, num_pts) -> list of dicts``.
- building blocks: :class:`DeformableAttention` (pure PyTorch, reusable on any raster), :class:`ResNetLite`,
  :class:`PVNeck`, :class:`BEVEncoder`, :class:`SparseLifter`, :class:`MapDecoder`.

This package imports ``safemap_geo.geometry`` and ``safemap_geo.utils.io`` (the safe torch-file reader) only
(never ``data``, ``lit`` or ``cli``).
"""

from safemap_geo.models.attention import DeformableAttention, deformable_sample
from safemap_geo.models.backbone import BasicBlock, PVNeck, ResNetLite
from safemap_geo.models.bev_encoder import BEVEncoder, SparseLifter
from safemap_geo.models.decoder import MapDecoder, inverse_sigmoid
from safemap_geo.models.losses import MapCriterion, sigmoid_focal_loss
from safemap_geo.models.maptr import MapTRLite, validate_inputs
from safemap_geo.models.matcher import HungarianMatcher
from safemap_geo.models.targets import build_targets, permutation_set, rasterize_polylines, resample_polyline

__all__ = [
    "BEVEncoder",
    "BasicBlock",
    "DeformableAttention",
    "HungarianMatcher",
    "MapCriterion",
    "MapDecoder",
    "MapTRLite",
    "PVNeck",
    "ResNetLite",
    "SparseLifter",
    "build_targets",
    "deformable_sample",
    "inverse_sigmoid",
    "permutation_set",
    "rasterize_polylines",
    "resample_polyline",
    "sigmoid_focal_loss",
    "validate_inputs",
]
