# @package _global_
# The long protocol of issue 6's comparison, control arm: robust_maskaug for 3x the steps (3600 at batch 4,
# validation every 1200). Pair it with robust_safemap_long (same data, schedule, steps, masking and start).
#   safemap-train experiment=robust_maskaug_long seed=0
defaults:
  - robust_maskaug

model_name: baseline+maskaug-3600
trainer:
  max_steps: 3600
  max_time: "00:01:10:00"  # a guard only (about 47 min per one-thread run here)
  val_check_interval: 1200
