# safemap-gen: render a SynthRoad gallery (camera mosaics + BEV ground truth) and a corruption gallery.
#   safemap-gen                                          # 4 val samples, PNGs in the Hydra run dir
#   safemap-gen num_samples=8 split=train out_dir=outputs/gallery
#   safemap-gen image_size=[128,224] rig=argoverse2 corruptions=[fog,snow] severities=[hard]
defaults:
  - _self_
  # the camera rig group (conf/rig/): rig=argoverse2 selects the Argoverse 2 preset (only its preset is read)
  - rig: nuscenes
  - paths: default
  - hydra: default
  - optional local: default

task_name: gen
# dataset seed, split and the samples shown (indices start_index .. start_index + num_samples - 1)
seed: 0
split: val
num_samples: 4
start_index: 0
image_size: [192, 352]
# SynthRoad appearance knobs
occluders: true
texture_strength: 1.0
lighting_jitter: 1.0
# where the PNGs go; null: the Hydra run dir
out_dir: null
dpi: 100
gallery: true
corruption_gallery: true
# the sample of the corruption gallery (an index of the split), the corruption seed, and which rows/columns
corruption_index: 0
corruption_seed: 0
# null: all 8 MapBench corruptions / all 3 severities
corruptions: null
severities: null
# MapBench's code or its printed table where they disagree (mapbench_code | mapbench_table), and how the
# corruptions reach the rendered size from the rig's native one (scaled | native); docs/eval.md
corruption_protocol: mapbench_code
corruption_resolution: scaled
