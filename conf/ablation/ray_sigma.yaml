# @package _global_
# Azimuth standard deviation (degrees) of the ray sampler; null = half the missing camera's hfov (default).
#   safemap-train -m experiment=demo ablation=ray_sigma [hydra/launcher=joblib_cpu]
defaults:
  - override /model: safemap_ray

model_name: safemap_ray-sigma-${model.gpvr.sigma_deg}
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
      model.gpvr.sigma_deg: 10,20,null
