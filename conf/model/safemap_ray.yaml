# SafeMap with the 3D (ray) reference-point sampler of G-PVR instead of the paper's image-space Gaussian.
defaults:
  - safemap
  - _self_

gpvr:
  sampler: ray
