# @package _global_
# `make demo`, stage 1: the MapTR-style baseline, 1000 steps at batch 4 (about 9 minutes on 2 CPU cores).
#   safemap-train experiment=demo
# On the defaults (50 x 25 BEV, 128 x 352 images, 2000 training scenes) it adds the MapTRv2 auxiliary BEV
# segmentation loss, which roughly doubles how fast the map head converges from scratch.
task_name: demo
tags: [demo]

data:
  batch_size: 4
  num_workers: 0

model:
  bev_seg: true

criterion:
  weight_seg: 1.0

trainer:
  max_steps: 1000
  val_check_interval: 500
  log_every_n_steps: 20

scheduler:
  warmup_steps: 100

callbacks:
  step_estimate:
    _target_: safemap_geo.lit.budget.StepTimeEstimate
    warmup_steps: 20
    # set by `make demo`: the demo's remaining minutes, and what follows this stage in steps of this stage
    budget_s: null
    later_steps: 0
    label: this run

hydra:
  run:
    dir: runs/demo/${model_name}
