# CSV always; TensorBoard when the tensorboard package is installed (skipped otherwise)
defaults:
  # its name (tensorboard) is the code default of lit/builders.tensorboard_logger
  - _self_
  - /code/tensorboard_logger@tensorboard

csv:
  _target_: lightning.pytorch.loggers.CSVLogger
  save_dir: ${paths.output_dir}
  name: csv
tensorboard:
  _target_: safemap_geo.lit.builders.tensorboard_logger
  save_dir: ${paths.output_dir}
