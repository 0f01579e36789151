# safemap-train: the main training config (layout after lightning-hydra-template).
#   safemap-train                                  # defaults below
#   safemap-train experiment=demo                  # a preset run
#   safemap-train trainer=ddp_cpu                  # Lightning DDP (gloo) on 2 CPU processes
#   safemap-train ckpt_path=last hydra.run.dir=runs/x   # resume the run in runs/x
#   safemap-train -m hparams_search=lr_wd          # a sweep (basic sweeper)
#   safemap-train -m ablation=a,b hydra/launcher=joblib   # ablations in parallel
# Each block states only what differs from the code: the code's defaults come first (the `code` nodes, read
# from the signatures: lit/config_defaults.py), then this file, then the groups.
defaults:
  - /code/bev_grid@grid
  - /code/lit_module@module
  - /code/map_criterion@criterion
  - /code/warmup_cosine@scheduler
  - _self_
  - rig: nuscenes
  - data: synthroad
  - model: maptr_lite
  - trainer: cpu
  - callbacks: default
  - logger: default
  - paths: default
  - hydra: default
  # auxiliary supervision (conf/supervision/: none, one_to_many, pv_seg, depth, dense, ...); an experiment's
  # recipe may choose one (`override /supervision: ...`), `supervision=...` swaps it
  - supervision: none
  - experiment: null
  - hparams_search: null
  - ablation: null
  - optional local: default

task_name: train
# label of this model in reports (safemap-eval rows); e.g. baseline, baseline+maskaug, safemap
model_name: baseline
tags: []
seed: 42
# null: fresh run; last: <run dir>/checkpoints/last.ckpt of this run dir (re-run the same command with a fixed
# hydra.run.dir to resume; starts fresh when there is none yet); or a run directory; or a .ckpt file
ckpt_path: null
train: true
# metric returned to hydra sweepers
optimized_metric: val/mAP

# evaluate a checkpoint at the end of training into the run directory: report.json/md/csv (what
# `safemap-report <sweep dir>` gathers); other keys as in eval.yaml's `eval` node
eval_after:
  enabled: false
  # best (selected on val/mAP) or last (the end of training)
  checkpoint: best
  # test: nothing is selected on it (report these); val: what the selection used
  split: test
  conditions: [full, missing]
  num_vis: 2

# the BEV window shared by data, model and criterion (the camera rig is the `rig` group): the map window and
# 1.2 m cells (50 x 25 BEV, what trains at >= 10 samples/s on 2 CPU cores), lit/factories.bev_grid's defaults
grid:
  _target_: safemap_geo.lit.factories.bev_grid

# MapLitModule options (lit/module.py; the model and the criterion are built from `model` and `criterion`):
# num_pts, top_k, backbone_lr_mult (1: the backbone trains from scratch here; MapTR uses 0.1 for an
# ImageNet-pretrained backbone), backbone_prefixes, lr_mults (more learning-rate groups {parameter-name prefix:
# multiplier}, e.g. module.lr_mults={gpvr:10.0}; the longest prefix wins), nonfinite_loss (a NaN/inf training
# loss: error = stop, naming the step and the loss terms | skip = no optimiser step for that batch, counted in
# train/nonfinite_skipped), view_masking (random view masking in training: per sample, with probability prob,
# k random views are dropped; persistent: in sequences the dropped views stay dropped in the item's previous
# frames)
module:
  view_masking:
    seed: ${seed}

# MapCriterion (models/losses.py): the loss weights keep the code's defaults (weight_seg: BEV segmentation, needs
# model.bev_seg; weight_pv_seg: perspective-view segmentation, needs model.pv_seg; both off)
criterion:
  _target_: safemap_geo.models.MapCriterion
  grid: ${grid}

optimizer:
  _target_: torch.optim.AdamW
  _partial_: true
  lr: 6.0e-4
  weight_decay: 0.01
  # one fused kernel over all parameters: on CPU the default per-parameter loop costs several times more
  fused: true

scheduler:
  _target_: safemap_geo.lit.schedules.warmup_cosine
  _partial_: true
  warmup_ratio: 0.333
