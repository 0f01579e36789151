# @package _global_
# Depth supervision (supervision=depth) plus a lift that weighs each pillar height by the predicted depth
# distribution along its ray instead of today's masked mean (models/depth_lift.py; not exportable to ONNX).
model:
  depth_bins: 60
  depth_lift: true
criterion:
  weight_depth: 3.0
