# @package _global_
# Azimuth standard deviation (degrees) of the ray sampler; null = half the missing camera's hfov (default).
#   safemap-train -m experiment=demo ablation=ray_sigma [hydra/launcher=joblib_cpu]
defaults:
  - base

model_name: safemap_ray-sigma-${model.gpvr.sigma_deg}
# the ray sampler (what model/safemap_ray.yaml selects)
model:
  gpvr:
    sampler: ray

hydra:
  sweeper:
    params:
      model.gpvr.sigma_deg: 10,20,null
