# @package _global_
# Grid search of the optimiser with Hydra's basic sweeper (the metric is `optimized_metric`, returned by
# safemap-train):   safemap-train -m hparams_search=lr_wd experiment=demo
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      optimizer.lr: 3.0e-4,6.0e-4,1.2e-3
      optimizer.weight_decay: 0.01,0.05
