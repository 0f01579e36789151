# @package _global_
# The reference baseline: the demo recipe on 20000 training scenes for 5500 steps (about 45 minutes of
# training on 2 CPU cores), the start of every robust fine-tune (protocol=finetune).
#   safemap-train experiment=reference
defaults:
  - /recipe: demo
  - override /data: synthroad_20k

task_name: reference
tags: [reference]

trainer:
  max_steps: 5500
  val_check_interval: 1000

scheduler:
  warmup_steps: 200

hydra:
  run:
    dir: runs/reference/${model_name}
