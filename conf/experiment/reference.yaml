# @package _global_
# The reference run: at most about 60 minutes of training on 2 CPU cores.
#   safemap-train experiment=reference
defaults:
  - override /trainer: cpu

task_name: reference
model_name: baseline
tags: [reference]

data:
  train_size: 6000
  val_size: 200
  test_size: 200
  batch_size: 8
  num_workers: 1
  image_size: [128, 352]

grid:
  resolution: 0.6    # 100 x 50 BEV

trainer:
  max_steps: 3000
  val_check_interval: 500
  log_every_n_steps: 20

scheduler:
  warmup_steps: 300
