# @package _global_
# D-BEVC distance between incomplete- and complete-view BEV features (paper: L2 beats L1; KL worst).
#   safemap-train -m experiment=demo ablation=dbevc_distance [hydra/launcher=joblib_cpu]
defaults:
  - base

model_name: safemap_cor-${model.dbevc.distance}

hydra:
  sweeper:
    params:
      model.dbevc.distance: mse,l1,kl
