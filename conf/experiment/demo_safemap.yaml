# @package _global_
# `make demo`, stage 3: SafeMap (G-PVR with the paper's image-space Gaussian sampler + D-BEVC, model/safemap.yaml)
# fine-tuned from the demo baseline with the protocol of baseline+maskaug.
#   safemap-train experiment=demo_safemap                         # image-space sampler
#   safemap-train experiment=demo_safemap model.gpvr.sampler=ray model_name=safemap-ray
defaults:
  - /recipe: demo
  # the training protocol (conf/protocol/): what it starts from, steps, masking; `protocol=...` swaps it
  - /protocol: demo_finetune
  - override /model: safemap

model_name: safemap-image
