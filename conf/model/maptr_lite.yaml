# The MapTR-style baseline network (an nn.Module); MapLitModule wraps it with the criterion and optimiser.
# Every argument keeps MapTRLite's default (models/maptr.py, the `code/maptr_lite` node) unless set here or
# overridden (model.num_vec=10, model.masking_style=naive: lift the black image instead of the available
# views only, model.temporal_fusion=true: fuse the previous key frame's BEV, needs data.sequence,
# model.pv_seg=true: a perspective-view segmentation head, trained with criterion.weight_pv_seg=2.0, ...).
defaults:
  - /code/maptr_lite@_here_
  - _self_

_target_: safemap_geo.models.MapTRLite
rig: ${rig}
grid: ${grid}
# the points per vector of the model and of its targets are one value
num_pts: ${module.num_pts}
