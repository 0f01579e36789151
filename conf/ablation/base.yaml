# @package _global_
# What every SafeMap ablation shares (not a sweep by itself): the SafeMap model, view masking as in
# baseline+maskaug (one view dropped with probability 0.5), and one run folder per sweep job named after the run.
defaults:
  - /masking/one_view
  - override /model: safemap

hydra:
  mode: MULTIRUN
  sweep:
    subdir: ${hydra.job.num}_${model_name}
