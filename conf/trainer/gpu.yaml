# One accelerator (CUDA, else MPS, else CPU: Lightning's `auto`) in bfloat16 mixed precision: float32
# weights and optimiser state, bf16 autocast for the convolutions, attention and matmuls (the sparse lifting
# and G-PVR's sampling operator stay in float32).
#   safemap-train trainer=gpu experiment=reference
defaults:
  - cpu

accelerator: auto
precision: bf16-mixed
