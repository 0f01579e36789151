# SafeMap (ICML 2025): MapTRLite + G-PVR (missing-view PV reconstruction) + D-BEVC (BEV distillation).
# Every MapTRLite setting comes from maptr_lite.yaml; SafeMap is a MapTRLite subclass, so parameter names
# (and module.backbone_prefixes) are the baseline's. Train it with view masking on, e.g.
#   safemap-train model=safemap model_name=safemap module.view_masking.prob=1.0
#   safemap-train model=safemap model.init_from=runs/demo/baseline/checkpoints/last.ckpt ...   # fine-tune
# Total loss: L_map + gpvr.rec_weight * L_rec + dbevc.weight * L_cor (0.05 and 5, the paper's).
defaults:
  - maptr_lite
  - _self_

_target_: safemap_geo.models.safemap.SafeMap
# a MapTRLite checkpoint (Lightning .ckpt, network under `model.`) to start from; null: from scratch
init_from: null
# one backbone pass for teacher and student (auto: unless BatchNorm in training mode mixes the views)
shared_pv: auto
gpvr:
  enabled: true
  # image (the paper's Gaussian in panorama columns) | ray (Gaussian in azimuth through the rig geometry)
  # | uniform (Standard-PVR) | mean (Mean-PVR, no attention)
  sampler: image
  # image sampler: standard deviation of p_x in feature columns (paper: 3, stable over 1..5)
  sigma: 3.0
  # ray sampler: azimuth standard deviation in degrees; null = half the missing camera's hfov
  sigma_deg: null
  num_points: 8
  num_heads: 4
  # MAE-style refinement blocks; 1 keeps the one-missing-view latency within 3% (benchmarks/bench_safemap.py)
  num_blocks: 1
  mlp_ratio: 2.0
  dropout: 0.0
  # redraw the reference points every training step (inference always uses the stored draws)
  resample: false
  seed: 0
  rec_weight: 0.05
  # blocks after the first re-sample the panorama with offsets from the updated queries (models/gpvr_variants.py)
  refine_sampling: false
  # temporal ray-space G-PVR: also read frame t-1 through the ego motion (sampler=ray, needs data.sequence)
  temporal: false
  depth_range: [4.0, 40.0]
dbevc:
  enabled: true
  # mse (paper's best) | l1 | kl (channel-softmax per BEV cell)
  distance: mse
  weight: 5.0
  tau: 1.0
