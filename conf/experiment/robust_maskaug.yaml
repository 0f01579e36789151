# @package _global_
# Issue 6's measured comparison, control arm: the reference baseline (experiment=reference) fine-tuned with
# random view masking (one view dropped with probability `module.view_masking.prob` per sample), no G-PVR and
# no D-BEVC, for exactly the steps, data and schedule of the SafeMap arms (robust_safemap).
#   safemap-train experiment=reference                  # once: runs/reference/baseline/checkpoints/last.ckpt
#   safemap-train experiment=robust_maskaug seed=0
defaults:
  - reference
  - override /model: safemap

task_name: robust
model_name: baseline+maskaug
model:
  init_from: runs/reference/baseline/checkpoints/last.ckpt
  gpvr:
    enabled: false
  dbevc:
    enabled: false
module:
  view_masking:
    prob: 0.5
    k: 1
optimizer:
  lr: 3.0e-4
trainer:
  max_steps: 1200
  max_time: "00:00:40:00"  # a guard only: the arms are defined by max_steps
  val_check_interval: 600
scheduler:
  warmup_steps: 50

hydra:
  run:
    dir: runs/robust/${model_name}-s${seed}
