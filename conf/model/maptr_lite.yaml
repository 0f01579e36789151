# The MapTR-style baseline network (an nn.Module); MapLitModule wraps it with the criterion and optimiser.
_target_: safemap_geo.models.MapTRLite
rig: ${rig}
grid: ${grid}
num_classes: 3
num_vec: 50
num_pts: ${module.num_pts}
pv_channels: 64
bev_channels: 128
heights: [-0.5, 0.0, 0.5, 1.0]
stack_heights: true
backbone_widths: [32, 64, 128]
backbone_blocks: [0, 1, 1]
pv_stride: 16
neck_levels: 2
bev_mid_channels: 64
bev_blocks: 1
d_model: 128
num_layers: 3
num_heads: 4
num_points: 4
ffn_dim: 256
dropout: 0.0
bev_seg: false
norm: bn
# informed: lift the available views only, coverage known to the BEV encoder | naive: lift the black image
masking_style: informed
# fuse the previous key frame's BEV warped by the ego motion (needs data.sequence)
temporal_fusion: false
# the previous key frame the temporal modules read (1: t-1; 4: t-4, needs data.sequence.frames >= 4)
temporal_frame: 1
