# @package _global_
# `make demo`, stage 2: the reviewers' control, baseline+maskaug: the demo baseline fine-tuned with random view
# masking only (no G-PVR, no D-BEVC), with the protocol of the SafeMap fine-tune (protocol/demo_finetune.yaml).
#   safemap-train experiment=demo_maskaug
defaults:
  - demo
  # the training protocol (conf/protocol/): what it starts from, steps, masking; `protocol=...` swaps it
  - /protocol: demo_finetune
  - override /model: safemap

model_name: baseline+maskaug
model:
  gpvr:
    enabled: false
  dbevc:
    enabled: false
