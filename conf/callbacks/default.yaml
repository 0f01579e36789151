defaults:
  - _self_
  - /code/bev_picture_logger@bev_pictures
  - /code/step_cost@step_cost

model_checkpoint:
  _target_: safemap_geo.lit.checkpoint.AtomicModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: best
  monitor: val/mAP
  mode: max
  save_top_k: 1
  save_last: true
  auto_insert_metric_name: false
  enable_version_counter: false
  # last.ckpt is also written every n optimiser steps between validations (and after every validation, at
  # the end of training and on SIGTERM / Ctrl-C); best.ckpt is chosen at validations only
  every_n_train_steps: 250
  save_on_train_epoch_end: null
lr_monitor:
  _target_: lightning.pytorch.callbacks.LearningRateMonitor
  logging_interval: step
progress_bar:
  _target_: safemap_geo.lit.tracking.ResumableProgressBar
  refresh_rate: 10
# BEV prediction-vs-GT pictures of the first validation samples in TensorBoard (logger=default / tensorboard);
# num_samples and score_threshold keep the code's defaults
bev_pictures:
  _target_: safemap_geo.lit.tracking.BevPictureLogger
# CPU-seconds and wall seconds per training step (validation and data loading excluded) in
# <run dir>/step_cost.json, kept across resumes (lit/budget.StepCost)
step_cost:
  _target_: safemap_geo.lit.budget.StepCost
