# Argoverse 2 sensor logs read from their own files (pyarrow, the [av2] extra; no av2 package):
#   safemap-train data=av2 data.root=/data/av2/sensor
# <root>/{train,val,test}/<log id>/{calibration/*.feather, city_SE3_egovehicle.feather, map/*.json, sensors/}.
# 7 ring cameras; images keep their aspect (scaled to fit, zero-padded: the portrait front centre is padded).
# It selects the Argoverse 2 rig (rig/argoverse2.yaml: the model's cameras, and the default calibration; each
# batch brings its own). Other options keep the code's defaults (the `code/argoverse2` node), as data=nuscenes.
# split_scheme: official (the train/ val/ test/ folders) or disjoint (StreamMapNet's geographically disjoint
# train / val log lists, data/resources/av2_splits_disjoint.json, each log found in any of the three folders).
# lidar_depth: each sample's depth targets from its sweep (sensors/lidar/<timestamp_ns>.feather, one file read
# per sample; off by default), for depth supervision: data.lidar_depth=true supervision=depth.
defaults:
  - /code/argoverse2@_here_
  - override /rig@_global_.rig: argoverse2
  - _self_

_target_: safemap_geo.data.real.argoverse2.Argoverse2DataModule
root: ???
# about the 2048 x 1550 aspect of the six landscape cameras
image_size: [192, 256]
cameras: [ring_front_center, ring_front_left, ring_front_right, ring_side_left, ring_side_right, ring_rear_left, ring_rear_right]
num_workers: 1
seed: ${seed}
cache_dir: ${paths.cache_dir}
