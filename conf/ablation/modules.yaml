# @package _global_
# G-PVR on/off x D-BEVC on/off (4 runs). Both off is baseline+maskaug trained inside SafeMap (the MapTRLite
# path with view masking); G-PVR off + D-BEVC on lifts the masked mean of the available views and distils.
#   safemap-train -m experiment=demo ablation=modules [hydra/launcher=joblib_cpu]
defaults:
  - base

model_name: safemap_gpvr-${model.gpvr.enabled}_dbevc-${model.dbevc.enabled}

hydra:
  sweeper:
    params:
      model.gpvr.enabled: true,false
      model.dbevc.enabled: true,false
