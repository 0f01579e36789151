# @package _global_
# Weight of L_rec (paper: 0.05) with G-PVR's learning rate x10 (module.lr_mults): when fine-tuning a baseline,
# G-PVR starts from scratch while the rest is trained already. On SynthRoad (make study protocol, 200 val scenes)
# rec_weight 1.0 gave 69.4 +- 0.3 mean one-missing mAP (2 seeds) vs 68.8 +- 0.4 with the paper's 0.05 at lr x1.
#   safemap-train -m experiment=demo ablation=rec_weight [hydra/launcher=joblib_cpu]
defaults:
  - base

model_name: safemap_rec-${model.gpvr.rec_weight}
module:
  lr_mults:
    gpvr: 10.0
hydra:
  sweeper:
    params:
      model.gpvr.rec_weight: 0.05,1.0,5.0
