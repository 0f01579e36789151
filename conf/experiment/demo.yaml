# @package _global_
# `make demo`: about 10 minutes of training on 2 CPU cores, then safemap-eval into runs/demo.
#   safemap-train experiment=demo
defaults:
  - override /trainer: cpu

task_name: demo
model_name: baseline
tags: [demo]

data:
  train_size: 2000
  val_size: 100
  test_size: 100
  batch_size: 8
  num_workers: 1
  image_size: [128, 352]

grid:
  resolution: 0.75   # 80 x 40 BEV (MapTR-nano's cell size)

trainer:
  max_steps: 450
  val_check_interval: 150
  log_every_n_steps: 10

scheduler:
  warmup_steps: 50

hydra:
  run:
    dir: runs/demo/${model_name}
