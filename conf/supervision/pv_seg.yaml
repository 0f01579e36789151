# @package _global_
# Perspective-view segmentation of the map elements (MapTRv2, weight 2): the GT polylines drawn into each camera's
# PV feature map, a head on the PV features, BCE over the available views (models/pv_targets.py).
model:
  pv_seg: true
criterion:
  weight_pv_seg: 2.0
