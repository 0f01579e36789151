# nuScenes v1.0 read from its own files (no devkit): safemap-train data=nuscenes data.root=/data/nuscenes
# <root>/v1.0-trainval|v1.0-mini/*.json, <root>/samples/CAM_*/, <root>/maps/expansion/<location>.json (v1.3+).
# The sample index (calibration + map GT per key frame) is built once into <cache_dir>/index/ and reused.
# v1.0-mini: data.version=v1.0-mini data.train_split=mini_train data.val_split=mini_val data.test_split=mini_val
# Other options keep the code's defaults (the `code/nuscenes` node, data/real/): version, the splits,
# batch_size, skip_missing (drop and count samples with a missing / corrupt image or a dangling token instead
# of stopping), train_size / val_size / test_size (the first N samples of a split; null: all), split_scheme:
# official (the devkit's scene lists) or disjoint (StreamMapNet's geographically disjoint train / val scenes,
# data/resources/nuscenes_splits_disjoint.json): data.split_scheme=disjoint.
# lidar_depth: each sample's depth targets from its key-frame LIDAR_TOP sweep (samples/LIDAR_TOP/*.pcd.bin, one
# file read per sample; off by default), for depth supervision: data.lidar_depth=true supervision=depth.
defaults:
  - /code/nuscenes@_here_
  - _self_

_target_: safemap_geo.data.real.nuscenes.NuScenesDataModule
root: ???
image_size: [128, 352]
cameras: [CAM_FRONT, CAM_FRONT_RIGHT, CAM_FRONT_LEFT, CAM_BACK, CAM_BACK_LEFT, CAM_BACK_RIGHT]
num_workers: 1
seed: ${seed}
cache_dir: ${paths.cache_dir}
