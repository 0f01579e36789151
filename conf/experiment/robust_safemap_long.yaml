# @package _global_
# The long protocol of issue 6's comparison, SafeMap arm, with the G-PVR setting that makes it reconstruct
# (session 3, docs/results/reconstruction_r2.md): G-PVR learning rate x10 (it starts from scratch while the rest
# of the network is trained) and L_rec weight 5 (the paper's 0.05 leaves R^2 < 0: no reconstruction). Differs
# from robust_maskaug_long only in the SafeMap modules (G-PVR, D-BEVC and G-PVR's learning-rate group).
#   safemap-train experiment=robust_safemap_long seed=0 [model.gpvr.sampler=ray model_name=safemap-ray-glr10rec5-3600]
defaults:
  - robust_maskaug_long

model_name: safemap-image-glr10rec5-3600  # the name of the runs in docs/results (G-PVR lr x10, rec 5)
model:
  gpvr:
    enabled: true
    sampler: image
    seed: ${seed}
    rec_weight: 5.0
  dbevc:
    enabled: true
module:
  lr_mults:
    gpvr: 10.0
