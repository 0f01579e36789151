# DDP under SLURM (with hydra/launcher=slurm, or your own sbatch + srun): one task per GPU, the node and task
# counts read from SLURM's variables inside the job. Lightning's SLURMEnvironment gives the ranks; its own
# SIGUSR1 auto-requeue is off because the submitit launcher requeues the job (README, "Scale out").
defaults:
  - ddp

devices: ${oc.decode:${oc.env:SLURM_NTASKS_PER_NODE,1}}
num_nodes: ${oc.decode:${oc.env:SLURM_NNODES,1}}
plugins:
  - _target_: lightning.pytorch.plugins.environments.SLURMEnvironment
    auto_requeue: false
