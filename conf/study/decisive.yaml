# The decisive SafeMap study (docs/temporal.md): where SafeMap's gain over view masking comes from.
#   safemap-study --study decisive --list            # the commands
#   safemap-study --study decisive --jobs 2          # run it (two stages at once; resumable: markers in <out>/.done)
#   safemap-study --study decisive --smoke --out /tmp/smoke   # the whole chain at toy size (a few steps each)
# Every arm fine-tunes the same reference baseline checkpoint with random view masking for the same steps; the
# numbers are scored on the `split` below with each run's last checkpoint (no selection on validation).
out: runs/decisive
reference:
  run: runs/reference/baseline
  experiment: reference
split: test
# torch threads per stage, fixed so that what a stage computes does not follow the machine (its cores,
# --jobs, the stages beside it): every stage one, the reference's training two
threads: 1
reference_threads: 2
eval_size: 200
seeds: [0, 1, 2]
# every arm's training protocol (conf/protocol/: 3600 steps); screened arms: fewer steps, the first seed only
protocol: finetune_long
screen_steps: 1200
# the override that turns a run into a sequence run (previous key frame 0.5 s back, data/synthroad/sequence.py)
sequence: "data.sequence={frames:1,dt:0.5,speed:[4.0,14.0]}"
conditions:
  single: [full, missing, random]
  sequence: [full, missing, persistent, random, "persistent-random:1"]
  # added for the first seed of every deciding arm and for the reference baseline (the mCE reference)
  first_seed: [corruption]
# further metrics of each kind of arm's evaluation (eval.also): sequence arms also score MapTracker's C-mAP on
# their full-view frames, every model's predictions tracked post hoc (the summary's C-mAP table)
also:
  sequence: [cmap]
# name: run label; experiment: the fine-tuning preset; overrides: what differs; decides: every seed and the full
# steps (else screened); sequence: trained and evaluated on sequences
arms:
  - {name: naive-maskaug, experiment: robust_maskaug, overrides: [model.masking_style=naive], decides: true}
  - {name: informed-maskaug, experiment: robust_maskaug, overrides: [], decides: true}
  - {name: naive-maskaug-noseg, experiment: robust_maskaug,
     overrides: [model.masking_style=naive, criterion.weight_seg=0.0], decides: false}
  - {name: informed-maskaug-noseg, experiment: robust_maskaug, overrides: [criterion.weight_seg=0.0], decides: false}
  # each screened arm is read against its deciding arm screened the same way (`<arm>-screen`): a 1200-step
  # fine-tune is another schedule, not the first third of a 3600-step one
  - {name: naive-maskaug-screen, experiment: robust_maskaug, overrides: [model.masking_style=naive], decides: false}
  - {name: informed-maskaug-screen, experiment: robust_maskaug, overrides: [], decides: false}
  - {name: safemap-image, experiment: robust_safemap_tuned, overrides: [], decides: true}
  - {name: safemap-ray, experiment: robust_safemap_tuned, overrides: [model.gpvr.sampler=ray], decides: true}
  # the reconstruction lifted as its own kind of evidence (gpvr.lift, models/evidence.py): the coverage input
  # tells observed, reconstructed and empty cells apart; where both reach a cell the observed views alone
  # count (observed) or a learned gate weighs them (gate). The two screens below did not separate the lifts
  # (docs/results/2026-12-24_lift_screens.md), so the deciding arm takes the one without a learned gate.
  # `swaps` scores the same checkpoints with G-PVR's output replaced (eval.gpvr_swap): by the training mean
  # (what reconstruction adds: <arm> - <arm>@mean), by the true features where another camera sees the ground
  # (the single-frame ceiling, @oracle_covered) and everywhere (@oracle)
  - {name: safemap-image-observed, experiment: robust_safemap_tuned, overrides: [model.gpvr.lift=observed],
     decides: true, swaps: [mean, oracle_covered, oracle]}
  # the screens also read what the reconstruction adds under each lift (@mean) and their covered ceiling
  - {name: safemap-image-gate-screen, experiment: robust_safemap_tuned, overrides: [model.gpvr.lift=gate],
     decides: false, swaps: [mean, oracle_covered]}
  - {name: safemap-image-observed-screen, experiment: robust_safemap_tuned, overrides: [model.gpvr.lift=observed],
     decides: false, swaps: [mean, oracle_covered]}
  - {name: safemap-ray-4blocks, experiment: robust_safemap_tuned,
     overrides: [model.gpvr.sampler=ray, model.gpvr.num_blocks=4, model.gpvr.refine_sampling=true], decides: false}
  - {name: safemap-ray-screen, experiment: robust_safemap_tuned, overrides: [model.gpvr.sampler=ray], decides: false}
  - {name: informed-maskaug+bevfusion, experiment: robust_maskaug, overrides: [model.temporal_fusion=true],
     decides: true, sequence: true}
  - {name: safemap-ray+bevfusion, experiment: robust_safemap_tuned,
     overrides: [model.gpvr.sampler=ray, model.temporal_fusion=true], decides: true, sequence: true}
  - {name: temporal-ray-gpvr, experiment: robust_safemap_tuned,
     overrides: [model.gpvr.sampler=ray, model.gpvr.temporal=true], decides: true, sequence: true}
  # reads the key frame 2 s back (t-4), where the ground behind the ego was in front of it (docs/temporal.md)
  - {name: temporal-ray-gpvr-2s, experiment: robust_safemap_tuned,
     overrides: ["data.sequence={frames:4,dt:0.5,speed:[4.0,14.0]}", model.temporal_frame=4, model.gpvr.sampler=ray,
                 model.gpvr.temporal=true], decides: false, sequence: true}
  - {name: temporal-ray-gpvr-screen, experiment: robust_safemap_tuned,
     overrides: [model.gpvr.sampler=ray, model.gpvr.temporal=true], decides: false, sequence: true}
# the draw-paired comparisons of <out>/comparisons.md (a - b in mAP points, paired by reference and seed, with
# the joint interval over seeds and shared test scenes; conditions: a kind or a list of names; target: the
# difference the claim needs; label: what the line reads). `safemap-study --study decisive --summary` writes it
# from the results so far.
compare:
  - {a: safemap-image, b: naive-maskaug, conditions: missing}
  - {a: safemap-image, b: informed-maskaug, conditions: missing}
  - {a: informed-maskaug, b: naive-maskaug, conditions: missing}
  - {a: safemap-ray, b: safemap-image, conditions: missing}
  # the lift: against the informed control (target +2), with many cameras missing, against the mean lift
  - {a: safemap-image-observed, b: informed-maskaug, conditions: missing, target: 2.0}
  - {a: safemap-image-observed, b: informed-maskaug, conditions: ["random:3"]}
  - {a: safemap-image-observed, b: informed-maskaug, conditions: ["random:4"]}
  - {a: safemap-image-observed, b: informed-maskaug, conditions: ["random:5"]}
  - {a: safemap-image-observed, b: safemap-image, conditions: missing}
  - {a: safemap-image-gate-screen, b: safemap-image-observed-screen, conditions: missing}
  - {a: safemap-image-gate-screen, b: safemap-image-gate-screen@mean, conditions: missing}
  - {a: safemap-image-observed-screen, b: safemap-image-observed-screen@mean, conditions: missing}
  - {a: safemap-image-gate-screen@oracle_covered, b: safemap-image-gate-screen, conditions: missing}
  - {a: safemap-image-observed-screen@oracle_covered, b: safemap-image-observed-screen, conditions: missing}
  # what reconstruction adds per missing camera, and the ceiling of perfect covered reconstruction
  - {a: safemap-image-observed, b: safemap-image-observed@mean, conditions: ["missing:CAM_FRONT"]}
  - {a: safemap-image-observed, b: safemap-image-observed@mean, conditions: ["missing:CAM_FRONT_RIGHT"]}
  - {a: safemap-image-observed, b: safemap-image-observed@mean, conditions: ["missing:CAM_FRONT_LEFT"]}
  - {a: safemap-image-observed, b: safemap-image-observed@mean, conditions: ["missing:CAM_BACK"]}
  - {a: safemap-image-observed, b: safemap-image-observed@mean, conditions: ["missing:CAM_BACK_LEFT"]}
  - {a: safemap-image-observed, b: safemap-image-observed@mean, conditions: ["missing:CAM_BACK_RIGHT"]}
  - {a: safemap-image-observed@oracle_covered, b: informed-maskaug, conditions: missing}
  - {a: safemap-image-observed@oracle, b: informed-maskaug, conditions: missing}
  - {a: temporal-ray-gpvr, b: informed-maskaug+bevfusion, conditions: ["persistent:CAM_FRONT"], target: 3.0}
  - {a: temporal-ray-gpvr, b: informed-maskaug+bevfusion, conditions: ["persistent:CAM_BACK"], target: 3.0}
  # the temporal module's own read: the same ray G-PVR and BEV fusion, with and without the temporal read
  - {a: temporal-ray-gpvr, b: safemap-ray+bevfusion, conditions: ["persistent:CAM_FRONT"],
     label: temporal module's own read}
  - {a: temporal-ray-gpvr, b: safemap-ray+bevfusion, conditions: ["persistent:CAM_BACK"],
     label: temporal module's own read}
  - {a: temporal-ray-gpvr, b: safemap-ray+bevfusion, conditions: persistent, label: temporal module's own read}
  - {a: safemap-ray+bevfusion, b: informed-maskaug+bevfusion, conditions: persistent}
  # what the previous frame adds while it still has the missing camera (the current frames are the same scenes)
  - {a: informed-maskaug+bevfusion, b: informed-maskaug, conditions: missing}
  # the screens, each against its deciding arm at the same (screened) steps
  - {a: naive-maskaug-noseg, b: naive-maskaug-screen, conditions: missing}
  - {a: informed-maskaug-noseg, b: informed-maskaug-screen, conditions: missing}
  - {a: informed-maskaug-noseg, b: naive-maskaug-noseg, conditions: missing}
  - {a: safemap-ray-4blocks, b: safemap-ray-screen, conditions: missing}
  - {a: temporal-ray-gpvr-2s, b: temporal-ray-gpvr-screen, conditions: persistent}
# --smoke: appended to every stage (toy sizes, a few steps; the corruption group is dropped)
smoke:
  train:
    - "data.image_size=[32,64]"
    - "data.train_size=8"
    - "data.val_size=4"
    - "data.test_size=4"
    - "data.batch_size=2"
    - "data.num_workers=0"
    - "data.cache_dir=null"
    - "grid.resolution=3.0"
    - "model.num_vec=10"
    - "model.pv_channels=16"
    - "model.bev_channels=16"
    - "model.backbone_widths=[8,16,32]"
    - "model.bev_mid_channels=16"
    - "model.d_model=32"
    - "model.num_layers=2"
    - "model.num_heads=2"
    - "model.ffn_dim=64"
    - "model.heights=[0.0]"
    - "scheduler.warmup_steps=1"
    - "trainer.max_steps=2"
    - "trainer.val_check_interval=2"
    - "trainer.log_every_n_steps=1"
    - "trainer.enable_progress_bar=false"
    - "trainer.enable_model_summary=false"
  eval: ["data.test_size=4", "data.batch_size=2"]
