# TensorBoard only (scalars and the BEV prediction pictures of validation): tensorboard --logdir runs/
# logger=default logs CSV and TensorBoard together.
tensorboard:
  _target_: safemap_geo.lit.builders.tensorboard_logger
  save_dir: ${paths.output_dir}
  name: tensorboard
