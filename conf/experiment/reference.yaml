# @package _global_
# The reference run: at most 60 minutes of training on 2 CPU cores (45 minutes of steps + validation).
#   safemap-train experiment=reference
# The demo's settings (50 x 25 BEV, batch 4, auxiliary BEV segmentation), trained 5x longer.
defaults:
  - demo

task_name: reference
model_name: baseline
tags: [reference]

data:
  train_size: 20000
  val_size: 100

trainer:
  max_steps: 5500
  max_time: "00:00:45:00"
  val_check_interval: 1000

scheduler:
  warmup_steps: 200

hydra:
  run:
    dir: runs/reference/${model_name}
