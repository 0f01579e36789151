# @package _global_
# `make demo`, stage 2: the reviewers' control, baseline+maskaug. The demo baseline fine-tuned with random
# view masking (one view dropped with probability 0.5 per sample), no G-PVR and no D-BEVC, for the same
# number of steps as the SafeMap fine-tune, so the two differ only in the SafeMap modules.
#   safemap-train experiment=demo_maskaug
defaults:
  - demo
  - override /model: safemap

model_name: baseline+maskaug
model:
  init_from: runs/demo/baseline/checkpoints/last.ckpt
  gpvr:
    enabled: false
  dbevc:
    enabled: false
module:
  view_masking:
    prob: 0.5
    k: 1
trainer:
  max_steps: 300
  val_check_interval: 300
scheduler:
  warmup_steps: 30
