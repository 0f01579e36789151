# relative paths resolve against the directory safemap-train / safemap-eval is started from (the repo root)
root_dir: .
log_dir: runs
cache_dir: .cache/synthroad
# the run directory Hydra made (hydra.run.dir)
output_dir: ${hydra:runtime.output_dir}
# free space the run directory needs before training starts (checkpoints, logs, reports), in MiB
min_free_mb: 100
