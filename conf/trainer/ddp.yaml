# Multi-GPU / multi-node DDP (NCCL) in bf16 mixed precision: `devices` GPUs per node (auto: all visible),
# `num_nodes` from NUM_NODES (1). Lightning picks the cluster environment itself: torchrun / torchelastic,
# SLURM (srun with one task per GPU; see trainer=ddp_slurm) or MASTER_ADDR / MASTER_PORT / NODE_RANK.
#   safemap-train trainer=ddp                              # every GPU of this machine
#   NUM_NODES=2 torchrun --nnodes 2 --nproc-per-node 4 ... -m safemap_geo.cli.train trainer=ddp trainer.devices=4
defaults:
  - gpu

devices: auto
num_nodes: ${oc.decode:${oc.env:NUM_NODES,1}}
strategy: ddp
sync_batchnorm: true
use_distributed_sampler: true
