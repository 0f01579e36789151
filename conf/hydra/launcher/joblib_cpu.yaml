# hydra-joblib-launcher with one process per core of this 2-core machine; each job is a full training run.
#   safemap-train -m ablation=a,b hydra/launcher=joblib_cpu
defaults:
  - joblib

n_jobs: 2
backend: loky
prefer: processes
