# @package _global_
# Fine-tune the demo baseline (runs/demo/baseline, experiment=demo) for 300 steps with one random view dropped
# with probability 0.5 per sample: the protocol of experiment=demo_maskaug and experiment=demo_safemap.
defaults:
  - /masking/one_view
  - _self_

model:
  init_from: runs/demo/baseline/checkpoints/last.ckpt
trainer:
  max_steps: 300
  val_check_interval: 300
scheduler:
  warmup_steps: 30
