# safemap-export: write SynthRoad splits in a real data set's on-disk format.
#   safemap-export out=/data/synthroad-nuscenes                     # v1.0-mini: 8 train + 2 val key frames
#   safemap-export out=DIR version=v1.0-trainval train_size=700 val_size=150 image_size=[450,800]
#   safemap-export format=av2 rig=argoverse2 out=DIR image_size=[775,1024]
defaults:
  - _self_
  # the camera rig group (conf/rig/): rig=argoverse2 selects the Argoverse 2 preset (only its preset is read)
  - rig: nuscenes
  - paths: default
  - hydra: default
  - optional local: default

task_name: export
# nuscenes (a v1.0 root: tables, map expansion v1.3, JPEGs) or av2 (sensor logs: feathers, map JSON, JPEGs;
# needs rig=argoverse2 and the [av2] extra)
format: nuscenes
# the root to write; required
out: ???
# nuscenes only: v1.0-mini (scenes named after mini_train / mini_val) or v1.0-trainval (train / val)
version: v1.0-mini
# official: scene / log names from the official lists; disjoint: from the geographically disjoint train / val
# lists (read back with data.split_scheme=disjoint)
split_scheme: official
train_size: 8
val_size: 2
# SynthRoad dataset seed (the scenes) and the seed of their poses in the map
seed: 0
pose_seed: 0
# rendered (and written) image size (H, W); nuScenes' own is [900, 1600], Argoverse 2's [1550, 2048]
# (its front centre camera is written portrait, transposed)
image_size: [900, 1600]
jpeg_quality: 95
# > 0: each sample is written as this many previous key frames (0.5 s apart, back along its lane) and itself,
# consecutive frames of one map (read back with data.sequence={frames:T} for C-mAP)
sequence_frames: 0
overwrite: false
