# @package _global_
# `make demo`, stage 2: the reviewers' control, baseline+maskaug: the demo baseline fine-tuned with random view
# masking only (model/masking_only.yaml: no G-PVR, no D-BEVC), with the protocol of the SafeMap fine-tune.
#   safemap-train experiment=demo_maskaug
defaults:
  - /recipe: demo
  # the training protocol (conf/protocol/): what it starts from, steps, masking; `protocol=...` swaps it
  - /protocol: demo_finetune
  - override /model: masking_only

model_name: baseline+maskaug
