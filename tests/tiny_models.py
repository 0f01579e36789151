"""The tiny map model the model, deploy and benchmark tests build (about 10 k parameters, 32 x 96 images).

``MapTRLite(rig, grid, **TINY)`` / ``SafeMap(rig, grid, gpvr=GPVR_TINY, **TINY)``, or the ``tiny_model``
fixture of tests/conftest.py; importable from every test module (``pythonpath = ["tests"]`` in
pyproject.toml).
"""

TINY = dict(
    num_vec=4,
    num_pts=5,
    pv_channels=16,
    bev_channels=16,
    bev_mid_channels=16,
    d_model=16,
    num_heads=2,
    num_points=2,
    ffn_dim=32,
    num_layers=2,
    backbone_widths=(8, 16, 16),
    heights=(0.0, 0.5),
)

#: SafeMap's G-PVR at test size (one re-sampling block, the default)
GPVR_TINY = dict(num_points=4, num_heads=2, num_blocks=1)
