# SafeMap (ICML 2025): MapTRLite + G-PVR (missing-view PV reconstruction) + D-BEVC (BEV distillation).
# Every MapTRLite setting comes from maptr_lite.yaml; SafeMap is a MapTRLite subclass, so parameter names
# (and module.backbone_prefixes) are the baseline's. Train it with view masking on, e.g.
#   safemap-train model=safemap model_name=safemap module.view_masking.prob=1.0
#   safemap-train model=safemap model.init_from=runs/demo/baseline/checkpoints/last.ckpt ...   # fine-tune
# Total loss: L_map + gpvr.rec_weight * L_rec + dbevc.weight * L_cor (0.05 and 5, the paper's).
# The gpvr / dbevc options and shared_pv keep the code's defaults (models/safemap.py gpvr_defaults /
# dbevc_defaults, from the signatures of build_gpvr, GPVR and DBEVC; the `code/safemap` node):
#   gpvr.sampler: image (the paper's Gaussian in panorama columns) | ray (Gaussian in azimuth through the rig
#     geometry) | uniform (Standard-PVR) | mean (Mean-PVR, no attention); gpvr.sigma: the image sampler's
#     standard deviation in feature columns; gpvr.sigma_deg: the ray sampler's, null = half the missing
#     camera's hfov; gpvr.num_blocks: MAE-style refinement blocks; gpvr.refine_sampling: later blocks re-sample
#     with offsets from the updated queries; gpvr.temporal: also read frame t-1 (sampler=ray, data.sequence)
#   gpvr.lift: how the reconstruction enters the BEV: mean (lifted as if observed) | observed (kept apart in
#     the coverage input; observed views only where they reach) | gate (kept apart; a learned per-cell gate
#     where both reach) (models/evidence.py)
#   dbevc.distance: mse (paper's best) | l1 | kl (channel-softmax per BEV cell)
#   shared_pv: auto (one backbone pass for teacher and student unless BatchNorm in training mode mixes views)
defaults:
  - /code/safemap@_here_
  - maptr_lite
  - _self_

_target_: safemap_geo.models.safemap.SafeMap
# a MapTRLite checkpoint (Lightning .ckpt, network under `model.`) to start from; null: from scratch. Read by
# lit/builders.build_model (not a SafeMap argument)
init_from: null
