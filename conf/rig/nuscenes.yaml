# The camera rig at the rendered image size, shared by data and model: a preset (lit/factories.camera_rig;
# preset nuscenes and every other default from the code's `code/camera_rig` node).
defaults:
  - /code/camera_rig@_here_
  - _self_

_target_: safemap_geo.lit.factories.camera_rig
image_size: ${data.image_size}
