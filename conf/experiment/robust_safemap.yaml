# @package _global_
# The robust fine-tune comparison, SafeMap arm: G-PVR (image-space sampler, the paper's loss weights) + D-BEVC
# under the protocol of robust_maskaug; the two differ only in the SafeMap modules.
#   safemap-train experiment=robust_safemap seed=0 [protocol=finetune_long]
#   safemap-train experiment=robust_safemap seed=0 model.gpvr.sampler=ray model_name=safemap-ray
defaults:
  - /recipe: demo
  # the training protocol (conf/protocol/): what it starts from, steps, masking; `protocol=...` swaps it
  - /protocol: finetune
  - override /data: synthroad_20k
  - override /model: safemap

model_name: safemap-image
model:
  gpvr:
    # G-PVR's reference-point draws follow the run's seed
    seed: ${seed}
