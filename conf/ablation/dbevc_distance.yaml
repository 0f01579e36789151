# @package _global_
# D-BEVC distance between incomplete- and complete-view BEV features (paper: L2 beats L1; KL worst).
#   safemap-train -m experiment=demo ablation=dbevc_distance [hydra/launcher=joblib_cpu]
defaults:
  - override /model: safemap

model_name: safemap_cor-${model.dbevc.distance}
module:
  view_masking:
    prob: 0.5
    k: 1

hydra:
  mode: MULTIRUN
  sweep:
    subdir: ${hydra.job.num}_${model_name}
  sweeper:
    params:
      model.dbevc.distance: mse,l1,kl
