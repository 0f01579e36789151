# The Argoverse 2 ring-camera rig (7 cameras) at the rendered image size; data=av2 selects it.
defaults:
  - nuscenes
  - _self_

preset: argoverse2
