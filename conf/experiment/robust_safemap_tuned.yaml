# @package _global_
# The SafeMap arm with the G-PVR setting that makes it reconstruct (docs/results/2026-12-12_gpvr_tuning.md):
# G-PVR learning rate x10 (it starts from scratch while the rest of the network is trained) and L_rec weight 5
# (the paper's 0.05 leaves R^2 < 0: no reconstruction). Pair it with robust_maskaug under the same protocol.
#   safemap-train experiment=robust_safemap_tuned protocol=finetune_long seed=0 [model.gpvr.sampler=ray]
defaults:
  - /recipe: demo
  # the training protocol (conf/protocol/): what it starts from, steps, masking; `protocol=...` swaps it
  - /protocol: finetune
  - override /data: synthroad_20k
  - override /model: safemap

model_name: safemap-image-tuned
model:
  gpvr:
    # G-PVR's reference-point draws follow the run's seed
    seed: ${seed}
    rec_weight: 5.0
module:
  lr_mults:
    gpvr: 10.0
