# @package _global_
# Fine-tune the reference baseline (runs/reference/baseline, experiment=reference) for 1200 steps at lr 3e-4 with
# one random view dropped with probability 0.5 per sample, on the reference's 20000 training scenes: the
# protocol of experiment=robust_maskaug / robust_safemap (`make study`).
task_name: robust
tags: [robust]
data:
  train_size: 20000
model:
  init_from: runs/reference/baseline/checkpoints/last.ckpt
module:
  view_masking:
    prob: 0.5
    k: 1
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
