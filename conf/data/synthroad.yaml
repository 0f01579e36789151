# SynthRoad, rendered on the fly (data/synthroad/datamodule.py). Every option not set here keeps the code's
# default (the `code/synthroad` node): train_size, batch_size, image_size (128 x 352), sequence, ...
defaults:
  - /code/synthroad@_here_
  - _self_

_target_: safemap_geo.data.SynthRoadDataModule
val_size: 100
test_size: 100
num_workers: 1
seed: ${seed}
rig: ${rig}
cache_dir: ${paths.cache_dir}
# bound on the sample cache (uint8 images, least recently used removed first; the defaults take about 1.8 GB)
cache_max_gb: 4.0
# sequence (null: single frames): previous key frames per item, e.g. {frames: 1, dt: 0.5, speed: [4.0, 14.0]}
# (data/synthroad/sequence.py)
