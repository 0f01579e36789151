# @package _global_
# Standard deviation (feature columns) of the image sampler's p_x ~ N(N_a * w / 2, sigma^2); paper: 3,
# stable over 1..5.   safemap-train -m experiment=demo ablation=sigma [hydra/launcher=joblib_cpu]
defaults:
  - override /model: safemap

model_name: safemap_sigma-${model.gpvr.sigma}
module:
  view_masking:
    prob: 0.5
    k: 1
model:
  gpvr:
    sampler: image

hydra:
  mode: MULTIRUN
  sweep:
    subdir: ${hydra.job.num}_${model_name}
  sweeper:
    params:
      model.gpvr.sigma: 1,3,5
