# Lightning DDP on CPU processes (gloo). `devices` processes per node; for several nodes set NUM_NODES and
# Lightning's usual variables on every node (MASTER_ADDR, MASTER_PORT, NODE_RANK; WORLD_SIZE is derived).
# Lightning launches the extra local processes by re-running the same command (Hydra-aware).
# Validation: every rank decodes its shard; predictions are all-gathered and every rank scores the whole set.
defaults:
  - cpu

devices: 2
num_nodes: ${oc.decode:${oc.env:NUM_NODES,1}}
strategy:
  _target_: lightning.pytorch.strategies.DDPStrategy
  process_group_backend: gloo
  find_unused_parameters: true
use_distributed_sampler: true
sync_batchnorm: false
