# @package _global_
# Depth supervision of the perspective-view features (MapTRv2 / BEVDepth, weight 3): a head classifying each PV
# cell's depth over 1 m bins from 1 to 61 m, cross-entropy against the rendered depth (models/depth.py). Without
# depth targets in the batch the loss is off (one log line says so).
model:
  depth_bins: 60
criterion:
  weight_depth: 3.0
