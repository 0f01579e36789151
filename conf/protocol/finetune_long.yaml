# @package _global_
# The fine-tune protocol for 3x the steps: 3600 at batch 4, validation every 1200.
#   safemap-train experiment=robust_maskaug protocol=finetune_long seed=0
defaults:
  - finetune

trainer:
  max_steps: 3600
  val_check_interval: 1200
hydra:
  run:
    dir: runs/robust-long/${model_name}-s${seed}
