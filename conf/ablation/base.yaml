# @package _global_
# What every SafeMap ablation shares (not a sweep by itself): the SafeMap model, view masking as in
# baseline+maskaug (one view dropped with probability 0.5), and one run folder per sweep job named after the run.
defaults:
  - override /model: safemap

module:
  view_masking:
    prob: 0.5
    k: 1

hydra:
  mode: MULTIRUN
  sweep:
    subdir: ${hydra.job.num}_${model_name}
