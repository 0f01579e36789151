# @package _global_
# Optuna (TPE) search of the optimiser, maximising `optimized_metric` (val/mAP) returned by safemap-train.
# Needs the [cluster] extra (hydra-optuna-sweeper).
#   safemap-train -m hparams_search=optuna_lr_wd experiment=demo
#   safemap-train -m hparams_search=optuna_lr_wd hydra/launcher=slurm hydra.sweeper.n_jobs=8
defaults:
  - override /hydra/sweeper: optuna

hydra:
  mode: MULTIRUN
  sweeper:
    direction: maximize
    study_name: lr_wd
    n_trials: 20
    n_jobs: 1
    sampler:
      seed: ${seed}
    params:
      optimizer.lr: tag(log, interval(1.0e-4, 3.0e-3))
      optimizer.weight_decay: tag(log, interval(1.0e-3, 1.0e-1))
