# @package _global_
# `make demo`, stage 1: the MapTR-style baseline, about 9 minutes of training on 2 CPU cores.
#   safemap-train experiment=demo
# Settings measured on 2 cores (see README): 50 x 25 BEV (1.2 m cells), batch 4, the MapTRv2 auxiliary BEV
# segmentation loss on (it roughly doubles how fast the map head converges from scratch), rendering on the fly.
defaults:
  - override /trainer: cpu

task_name: demo
model_name: baseline
tags: [demo]

data:
  train_size: 2000
  val_size: 100
  test_size: 100
  batch_size: 4
  num_workers: 0
  image_size: [128, 352]
  cache_dir: null

grid:
  resolution: 1.2   # 50 x 25 BEV

model:
  bev_seg: true

criterion:
  weight_seg: 1.0

trainer:
  max_steps: 1000
  # wall-clock guard: stop at 9 minutes even if the machine is slower than measured
  max_time: "00:00:09:00"
  val_check_interval: 500
  log_every_n_steps: 20

scheduler:
  warmup_steps: 100

hydra:
  run:
    dir: runs/demo/${model_name}
