# @package _global_
# What every demo-sized network of conf/experiment/ trains with, whatever its schedule (the experiment or its
# protocol/): batch 4 with the loaders in the main process, the MapTRv2 auxiliary BEV segmentation loss (on the
# 50 x 25 BEV and 128 x 352 images it roughly doubles how fast the map head converges from scratch), the step
# time estimate, and runs named under runs/demo/ (a protocol or an experiment renames them).
defaults:
  # the step-time estimate keeps its code defaults (lit/budget.StepTimeEstimate); `make demo` sets budget_s
  # (the demo's remaining minutes), later_steps (what follows this stage, in steps of this stage) and label
  - /code/step_time_estimate@callbacks.step_estimate
  - _self_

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
  log_every_n_steps: 20

callbacks:
  step_estimate:
    _target_: safemap_geo.lit.budget.StepTimeEstimate

hydra:
  run:
    dir: runs/demo/${model_name}
