# @package _global_
# Hybrid one-to-many matching (MapTRv2): extra training-only queries matched to the GT repeated k times, in their
# own attention group; evaluation and export read the one-to-one queries alone (models/one_to_many.py).
model:
  one_to_many:
    queries: 50
    k: 3
