# @package _global_
# Fine-tune the reference baseline (runs/reference/baseline, experiment=reference) for 1200 steps at lr 3e-4 with
# one random view dropped with probability 0.5 per sample: the protocol of experiment=robust_maskaug /
# robust_safemap (`make study`), on the reference's data (data=synthroad_20k, which those experiments select).
defaults:
  - /masking/one_view
  - _self_

task_name: robust
tags: [robust]
model:
  init_from: runs/reference/baseline/checkpoints/last.ckpt
optimizer:
  lr: 3.0e-4
trainer:
  max_steps: 1200
  val_check_interval: 600
scheduler:
  warmup_steps: 50
hydra:
  run:
    dir: runs/robust/${model_name}-s${seed}
