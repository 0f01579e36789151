# @package _global_
# G-PVR reference-point samplers (the paper's Mean- < Standard- < Gaussian-PVR, plus the 3D `ray` sampler):
#   safemap-train -m experiment=demo ablation=gpvr_sampler                         # 4 runs, one after the other
#   safemap-train -m experiment=demo ablation=gpvr_sampler hydra/launcher=joblib_cpu   # 2 at a time
defaults:
  - base

model_name: safemap_sampler-${model.gpvr.sampler}

hydra:
  sweeper:
    params:
      model.gpvr.sampler: mean,uniform,image,ray
