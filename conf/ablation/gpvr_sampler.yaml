# @package _global_
# G-PVR reference-point samplers (the paper's Mean- < Standard- < Gaussian-PVR, plus the 3D `ray` sampler):
#   safemap-train -m experiment=demo ablation=gpvr_sampler                         # 4 runs, one after the other
#   safemap-train -m experiment=demo ablation=gpvr_sampler hydra/launcher=joblib_cpu   # 2 at a time
defaults:
  - override /model: safemap

model_name: safemap_sampler-${model.gpvr.sampler}
module:
  view_masking:
    prob: 0.5   # as baseline+maskaug (experiment=demo_maskaug), so the rows compare at equal masking
    k: 1

hydra:
  mode: MULTIRUN
  sweep:
    subdir: ${hydra.job.num}_${model_name}
  sweeper:
    params:
      model.gpvr.sampler: mean,uniform,image,ray
