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


def images(b: int = 2, seed: int = 0):
    """(b, 6, 3, 32, 96) random images in [0, 1] for the six-camera tiny rig, seeded."""
    import torch

    return torch.rand(b, 6, 3, 32, 96, generator=torch.Generator().manual_seed(seed))


def view_mask(b: int, missing: dict):
    """(b, 6) bool, True = available; ``missing`` maps a sample to the cameras it lacks."""
    import torch

    m = torch.ones(b, 6, dtype=torch.bool)
    for i, cams in missing.items():
        m[i, cams] = False
    return m


#: the overrides (after tests/conftest.py's TINY_TRAIN) of a tiny SafeMap training run: two steps, every
#: sample with a view dropped
TINY_SAFEMAP_TRAIN = (
    "model=safemap",
    "module.view_masking.prob=1.0",
    "trainer.max_steps=2",
    "trainer.val_check_interval=2",
    "model_name=tiny-safemap",
)


def images_only(model):
    """``model`` wrapped without ``forward_pv``: run_benchmark then feeds it the masked images."""
    import torch

    class ImagesOnly(torch.nn.Module):
        def __init__(self, inner):
            super().__init__()
            self.model = inner

        def forward(self, images, view_mask=None):
            return self.model(images, view_mask=view_mask)

    return ImagesOnly(model)
