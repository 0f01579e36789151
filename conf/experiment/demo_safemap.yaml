# @package _global_
# `make demo`, stage 3: SafeMap (G-PVR with the paper's image-space Gaussian sampler + D-BEVC) fine-tuned from
# the demo baseline with the same view masking and steps as baseline+maskaug.
#   safemap-train experiment=demo_safemap                         # image-space sampler
#   safemap-train experiment=demo_safemap model.gpvr.sampler=ray model_name=safemap-ray
defaults:
  - demo_maskaug

model_name: safemap-image
model:
  gpvr:
    enabled: true
    sampler: image
  dbevc:
    enabled: true
