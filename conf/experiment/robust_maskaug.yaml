# @package _global_
# The robust fine-tune comparison, control arm: the reference baseline fine-tuned with random view masking
# only (model/masking_only.yaml: no G-PVR, no D-BEVC); protocol=finetune (1200 steps, default) or
# protocol=finetune_long (3600).
#   safemap-train experiment=reference                  # once: runs/reference/baseline/checkpoints/last.ckpt
#   safemap-train experiment=robust_maskaug seed=0 [protocol=finetune_long]
defaults:
  - /recipe: demo
  # the training protocol (conf/protocol/): what it starts from, steps, masking; `protocol=...` swaps it
  - /protocol: finetune
  - override /data: synthroad_20k
  - override /model: masking_only

model_name: baseline+maskaug
