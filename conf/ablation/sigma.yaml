# @package _global_
# Standard deviation (feature columns) of the image sampler's p_x ~ N(N_a * w / 2, sigma^2); paper: 3,
# stable over 1..5.   safemap-train -m experiment=demo ablation=sigma [hydra/launcher=joblib_cpu]
defaults:
  - base

model_name: safemap_sigma-${model.gpvr.sigma}
hydra:
  sweeper:
    params:
      model.gpvr.sigma: 1,3,5
