# @package _global_
# G-PVR on/off x D-BEVC on/off (4 runs). Both off is baseline+maskaug trained inside SafeMap (the MapTRLite
# path with view masking); G-PVR off + D-BEVC on lifts the masked mean of the available views and distils.
#   safemap-train -m experiment=demo ablation=modules [hydra/launcher=joblib_cpu]
defaults:
  - override /model: safemap

model_name: safemap_gpvr-${model.gpvr.enabled}_dbevc-${model.dbevc.enabled}
module:
  view_masking:
    prob: 0.5
    k: 1

hydra:
  mode: MULTIRUN
  sweep:
    subdir: ${hydra.job.num}_${model_name}
  sweeper:
    params:
      model.gpvr.enabled: true,false
      model.dbevc.enabled: true,false
