# TensorBoard only (scalars and the BEV prediction pictures of validation): tensorboard --logdir runs/
# logger=default logs CSV and TensorBoard together.
defaults:
  # its name (tensorboard) is the code default of lit/builders.tensorboard_logger
  - _self_
  - /code/tensorboard_logger@tensorboard

tensorboard:
  _target_: safemap_geo.lit.builders.tensorboard_logger
  save_dir: ${paths.output_dir}
