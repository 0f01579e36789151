# @package _global_
# `make demo`, stage 1: the MapTR-style baseline, 1000 steps at batch 4 (about 9 minutes on 2 CPU cores).
#   safemap-train experiment=demo
# The demo recipe (recipe/demo.yaml: batch 4, the auxiliary BEV segmentation loss) on the defaults (50 x 25 BEV,
# 128 x 352 images, 2000 training scenes), trained from scratch.
defaults:
  - /recipe: demo

trainer:
  max_steps: 1000
  val_check_interval: 500

scheduler:
  warmup_steps: 100
