# safemap-eval: evaluate a checkpoint under evaluation conditions and write report.json / report.md / PNGs.
#   safemap-eval ckpt_path=runs/train/<run>/checkpoints/best.ckpt
#   safemap-eval ckpt_path=runs/x eval.conditions=[full,missing,random,corruption] eval.baseline_report=...
# The model, rig, grid and data are rebuilt from the run config saved in the checkpoint; `data` below is
# merged onto the saved data config (e.g. data.val_size=50).
defaults:
  - _self_
  - paths: default
  - hydra: default
  - optional local: default

task_name: eval
# a .ckpt file or a run directory (its checkpoints/best.ckpt, else last.ckpt); required
ckpt_path: ???
# row label; null: the checkpoint's model_name (baseline when it has none)
model_name: null
seed: 42
# test (default: the split nothing is selected on; report these numbers) or val (what best.ckpt and
# hyper-parameters were selected on)
split: test
# merged onto the checkpoint's saved data config; null = keep the saved value. Paths saved in a checkpoint
# are never followed (SECURITY.md): cache_dir null renders the samples; give a folder to cache them there
data:
  # a real data set's root (data=nuscenes / data=av2 checkpoints): required, as saved paths are not followed
  root: null
  # the dataset seed of the scenes scored: the same for every model, whatever seed it was trained with
  # (SynthRoad draws each split's scenes from it); null keeps the checkpoint's, i.e. its training seed
  seed: 42
  val_size: null
  test_size: null
  batch_size: null
  num_workers: null
  cache_dir: null
# model classes besides the project's (MapTRLite, SafeMap) that a checkpoint may name as its model._target_,
# e.g. [my_lab.models.MyMapNet]; only list code you trust: building it runs it (SECURITY.md)
trusted_models: []

eval:
  # groups [full, missing, random, corruption] and/or single conditions (missing:CAM_FRONT, random:2,
  # corruption:fog:moderate)
  conditions: [full, missing]
  # seed of the random:<k> combinations and of the corruptions (per sample index)
  seed: 0
  # the metric of every row's mAP / AP: chamfer (MapTR's Chamfer AP) or iou (MapTRv2's IoU AP of 1 m
  # buffers, with mAP@0.5 and mAP@0.75 in the row's metrics)
  metric: chamfer
  # the metric's threshold set, named in every row: null (chamfer: maptr = 0.5, 1.0, 1.5 m; iou:
  # 0.50:0.05:0.95), maptr, strict (0.2, 0.5, 1.0 m, MapQR's mAP1), long_range (1.0, 1.5, 2.0 m) or a list
  thresholds: null
  # map range scored: null (the model's window), maptr (60 x 30 m) or long_range (100 x 50 m, StreamMapNet /
  # MapTracker) or [[x_min, x_max], [y_min, y_max]]; SynthRoad's GT is extracted in it, GT and predictions
  # are clipped to it
  range: null
  # further metrics in every row's `metrics`: iou, chamfer (with its default set) and cmap (sequence data:
  # MapTracker's C-mAP of the full condition, every model's predictions tracked post hoc)
  also: []
  # C-mAP scores the predictions above this confidence (MapTracker: 0.4)
  cmap_score_threshold: 0.4
  # MapBench corruptions: protocol mapbench_code (default: what MapBench's generator code does) or
  # mapbench_table (its printed table); resolution scaled (parameters scaled from the native camera size to the
  # rendered size) or native (corrupt at native_size, then resize; slow); native_size null: the rig preset's
  # native camera size (nuScenes 900 x 1600). docs/eval.md
  corruption:
    protocol: mapbench_code
    resolution: scaled
    native_size: null
  # a baseline report.json: CE reference for mCE (null: mCE of this model's own rows is not computed)
  baseline_report: null
  # keep rows of other models already in the run dir's report.json (rows of this model are replaced)
  append: true
  # BEV pictures of GT vs prediction for the first num_vis samples of the full condition
  num_vis: 4
  vis_score_threshold: 0.3
  top_k: 50
  batch_size: null
  num_workers: 0
  max_batches: null
  # SafeMap checkpoints only: switch G-PVR off at inference (missing views are left out of the lift, as the
  # baseline does) to measure what the reconstruction itself contributes; label the rows with model_name
  disable_gpvr: false
  # SafeMap checkpoints with G-PVR only: replace G-PVR's output for the missing views at inference with
  # none (nothing replaced), mean (the training mean feature per camera, position and channel: R^2 = 0),
  # oracle_covered (the complete images' features where an available camera sees the ground, G-PVR's output
  # elsewhere) or oracle (the complete images' features everywhere); rows labelled <model_name>@<mode>.
  # The oracles score view-dropping conditions of single-frame models only. docs/eval.md
  gpvr_swap: none
  # training batches of the mean of gpvr_swap=mean; null: all
  gpvr_swap_mean_batches: 25
  # sequence data only: what the model gets as its previous frames, to measure what it takes from them: keep,
  # blank (every previous view missing) or shuffle (another scene's previous frame of the same batch, under
  # this sample's ego motion); label the rows with model_name
  previous_frame: keep
  # SafeMap checkpoints only: also score G-PVR's reconstruction of each camera against its complete-view
  # features (R^2; the mean of the other views as reference) into reconstruction_<model_name>[-s<seed>].json
  reconstruction: false
  # training batches for the R^2 zero point (the mean feature per camera, position and channel); null: all
  reconstruction_reference_batches: 25
  # AP split by GT instance for every missing:/persistent: condition: inside the missing camera's wedge and
  # mostly seen by another camera (now or in the previous frame), inside and at most half seen, outside
  # (lit/wedge.py) into wedge_<model_name>[-s<seed>].json
  wedge_split: false
  # also write every condition's match record (each prediction's TP flags, each scene's GT counts) into
  # matches_<model_name>[-s<seed>].npz: the scene bootstrap of safemap-study --summary rescores it on
  # resampled scenes without running the model again (eval/bootstrap.py)
  save_matches: false
