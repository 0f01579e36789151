# hydra-submitit-launcher on SLURM for multi-node DDP training: each Hydra job is one SLURM job of `nodes`
# nodes x `tasks_per_node` tasks (one per GPU; pair with trainer=ddp_slurm). On preemption or time-out
# submitit requeues the job (at most max_num_timeout time-outs); with a fixed hydra.sweep.dir and
# ckpt_path=last the requeued job resumes from the run's last checkpoint. Set partition / account here or on
# the command line.
#   safemap-train -m hydra/launcher=slurm trainer=ddp_slurm experiment=reference ckpt_path=last \
#     hydra.sweep.dir=runs/cluster/reference hydra.launcher.partition=gpu
defaults:
  - submitit_slurm

nodes: 2
tasks_per_node: 4
gpus_per_node: 4
cpus_per_task: 8
mem_gb: 128
timeout_min: 1440
# SIGUSR2 this long before the time limit: submitit checkpoints the job state and requeues it
signal_delay_s: 300
max_num_timeout: 5
