# `make demo` (python -m safemap_geo.cli.demo): the models it trains and evaluates, in this order. Each model is
# an experiment of conf/experiment/ (the steps and everything else live there); a model with `init_from` is
# fine-tuned from that model's last checkpoint.
out: runs/demo
# every evaluation: the SynthRoad test split, each run's last checkpoint
conditions: [full, missing]
# minutes the demo should take; its first steps warn when it will not (nothing is cut short)
budget_min: 15
# for that time estimate only (never for what is computed): the cost of one step of each model relative to a
# baseline step, and of one evaluation in baseline steps (measured 2026-12-12: baseline 0.47 s/step, maskaug
# 0.37, SafeMap 0.44, an evaluation 26 s)
eval_cost: 55
models:
  - {name: baseline, experiment: demo, step_cost: 1.0}                       # MapTR-style baseline
  - {name: baseline+maskaug, experiment: demo_maskaug, init_from: baseline, step_cost: 0.8}   # random view masking
  - {name: safemap-image, experiment: demo_safemap, init_from: baseline, step_cost: 0.95}     # G-PVR + D-BEVC
