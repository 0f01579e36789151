# @package module.view_masking
# Random view masking in training: one random view (k, code default 1) dropped with probability 0.5 per sample.
# The masking of every fine-tune protocol and ablation.
prob: 0.5
