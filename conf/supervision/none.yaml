# @package _global_
# Supervision of the map learner, one option per component (benchmarks/bench_convergence.py trains each):
#   safemap-train experiment=demo supervision=one_to_many
#   safemap-train -m experiment=demo supervision=none,one_to_many,depth,pv_seg
# none: MapTR's set losses only (plus what the experiment adds, e.g. the demo recipe's BEV segmentation).
