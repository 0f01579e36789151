# Hydra's own settings for every safemap command; task_name picks the folder under runs/
run:
  dir: ${paths.log_dir}/${task_name}/${now:%Y-%m-%d_%H-%M-%S}
sweep:
  dir: ${paths.log_dir}/${task_name}/multirun/${now:%Y-%m-%d_%H-%M-%S}
  subdir: ${hydra.job.num}
job:
  chdir: false
