# @package _global_
# Issue 6's measured comparison, SafeMap arm: the reference baseline fine-tuned with G-PVR + D-BEVC under the
# same view masking, steps, data and schedule as robust_maskaug (they differ only in the SafeMap modules).
#   safemap-train experiment=robust_safemap seed=0                                        # image sampler
#   safemap-train experiment=robust_safemap seed=0 model.gpvr.sampler=ray model_name=safemap-ray
defaults:
  - robust_maskaug

model_name: safemap-image
model:
  gpvr:
    enabled: true
    sampler: image
    seed: ${seed}
  dbevc:
    enabled: true
