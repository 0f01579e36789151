# The seeded SafeMap comparison (`make study`): every arm fine-tunes the reference baseline with the same random
# view masking for the same steps; the arms differ in the SafeMap modules only.
#   safemap-study --list                  # the commands
#   safemap-study --jobs 2                # run it (two stages at once; resumable: markers in <out>/.done)
# Each run's last checkpoint is scored on the `split` below (no selection on validation).
out: runs/robust
reference:
  run: runs/reference/baseline
  experiment: reference
split: test
# torch threads per stage, fixed so that what a stage computes does not follow the machine (its cores,
# --jobs, the stages beside it): every stage one, the reference's training two
threads: 1
reference_threads: 2
eval_size: 200
seeds: [0, 1]
# null: the arms that do not decide (the module ablations) run the first seed at their experiment's steps
screen_steps: null
wedge_split: false
conditions:
  single: [full, missing, random]
  # added for the first seed of every deciding arm and for the reference baseline (the mCE reference)
  first_seed: [corruption]
arms:
  - {name: baseline+maskaug, experiment: robust_maskaug, decides: true}      # view masking alone
  - {name: safemap-image, experiment: robust_safemap, decides: true}         # G-PVR (image-space Gaussian) + D-BEVC
  - {name: safemap-ray, experiment: robust_safemap, overrides: [model.gpvr.sampler=ray], decides: true}
  - {name: gpvr-only, experiment: robust_safemap, overrides: [model.dbevc.enabled=false]}
  - {name: dbevc-only, experiment: robust_safemap, overrides: [model.gpvr.enabled=false]}
