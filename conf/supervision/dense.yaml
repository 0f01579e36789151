# @package _global_
# The dense auxiliary supervision together: perspective-view segmentation (weight 2) and depth over 1 m bins
# (weight 3), as supervision=pv_seg and supervision=depth set them.
model:
  pv_seg: true
  depth_bins: 60
criterion:
  weight_pv_seg: 2.0
  weight_depth: 3.0
