# @package _global_
# `make demo`, stage 1: the MapTR-style baseline, a fixed 1000 steps (no time limit: the same result on every
# machine; StepTimeEstimate says after 20 steps how long the run will take).
#   safemap-train experiment=demo
# Settings measured on 2 cores (see README): 50 x 25 BEV (1.2 m cells), batch 4, the MapTRv2 auxiliary BEV
# segmentation loss on (it roughly doubles how fast the map head converges from scratch), rendering on the fly
# into the sample cache (paths.cache_dir, uint8, about 0.8 MB per sample): the second epoch and every validation
# and evaluation after the first read the same pixels back instead of rendering them again.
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

grid:
  resolution: 1.2   # 50 x 25 BEV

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
