# SynthRoad with 20000 training scenes: the data of the reference baseline and of every robust fine-tune.
defaults:
  - synthroad
  - _self_

train_size: 20000
