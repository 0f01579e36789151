# @package _global_
# The reviewers' control: the demo baseline trained with random view masking (one view dropped with
# probability 0.5 per sample), labelled baseline+maskaug in reports.
defaults:
  - demo

model_name: baseline+maskaug
module:
  view_masking:
    prob: 0.5
    k: 1
