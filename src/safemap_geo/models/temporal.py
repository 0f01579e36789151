"""Temporal inputs and BEV temporal fusion: the previous key frame's BEV warped into the current ego frame.

A model that takes sequences gets, besides the current images, a :class:`TemporalInputs`: the previous
frames' images (B, T, N, 3, H, W), their view masks (B, T, N) and ``prev_T_ego`` (B, T, 4, 4), which maps
current-ego coordinates into each previous ego frame (``A_T_B``: B into A). Only the first previous frame
(``t-1``) is used by the modules here.

BEV temporal fusion (the standard route, as in BEVDet4D / StreamMapNet): every current BEV cell centre
``p`` goes to ``prev_T_ego @ p`` (on the ground, z = 0), the previous BEV is sampled there with
``grid_sample(align_corners=False)`` and a validity mask marks the cells whose source lies inside the
previous window; a small convolution of ``[bev, warped * valid, valid]`` is added to the current BEV. Its
last layer starts at zero, so a fine-tuned single-frame checkpoint starts from its own predictions.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
import torch.nn.functional as F
from kornia.geometry.linalg import transform_points
from torch import nn

from safemap_geo.geometry.bev_grid import BevGrid
from safemap_geo.geometry.checks import check_rig_grid

__all__ = ["BEVTemporalFusion", "TemporalInputs", "check_temporal_inputs", "warp_bev"]


class TemporalInputs(NamedTuple):
    """The previous key frames of a batch.

    Attributes:
        images: (B, T, N, 3, H, W) in [0, 1], frame ``t-1`` first.
        view_mask: (B, T, N) bool, True = available.
        prev_T_ego: (B, T, 4, 4) current ego -> previous ego frames.
    """

    images: torch.Tensor
    view_mask: torch.Tensor
    prev_T_ego: torch.Tensor


def check_temporal_inputs(prev: TemporalInputs, images: torch.Tensor) -> TemporalInputs:
    """Validate ``prev`` against the current images (B, N, 3, H, W); returns it on the images' device.

    Raises:
        ValueError: a shape that does not fit, a non-bool mask, NaN / inf in the poses or images.
    """
    if not isinstance(prev, TemporalInputs):
        raise ValueError(f"prev must be a TemporalInputs, got {type(prev).__name__}")
    b, n = images.shape[:2]
    im, vm, pose = prev
    if (
        not isinstance(im, torch.Tensor)
        or im.ndim != 6
        or im.shape[0] != b
        or tuple(im.shape[2:]) != tuple(images.shape[1:])
    ):
        raise ValueError(
            f"prev.images must be (B, T, N, 3, H, W) = ({b}, T, {', '.join(map(str, images.shape[1:]))}), "
            f"got {tuple(getattr(im, 'shape', ()))}"
        )
    t = im.shape[1]
    if not isinstance(vm, torch.Tensor) or vm.dtype != torch.bool or tuple(vm.shape) != (b, t, n):
        raise ValueError(
            f"prev.view_mask must be a bool tensor ({b}, {t}, {n}), got {getattr(vm, 'dtype', vm)} "
            f"{tuple(getattr(vm, 'shape', ()))}"
        )
    if not isinstance(pose, torch.Tensor) or tuple(pose.shape) != (b, t, 4, 4):
        raise ValueError(f"prev.prev_T_ego must be ({b}, {t}, 4, 4), got {tuple(getattr(pose, 'shape', ()))}")
    if not bool(torch.isfinite(pose).all()):
        raise ValueError("prev.prev_T_ego contains NaN or inf")
    if not bool(torch.isfinite(im.sum())) and not bool(torch.isfinite(im).all()):
        raise ValueError("prev.images contain NaN or inf")
    dev = images.device
    return TemporalInputs(im.to(dev), vm.to(dev), pose.to(device=dev, dtype=images.dtype))


def warp_bev(
    prev_bev: torch.Tensor, prev_T_ego: torch.Tensor, grid: BevGrid
) -> tuple[torch.Tensor, torch.Tensor]:
    """The previous BEV resampled on the current BEV cells.

    Args:
        prev_bev: (B, C, Hb, Wb) BEV of the previous frame (its own ego frame, layout of ``grid``).
        prev_T_ego: (B, 4, 4) current ego -> previous ego.
        grid: the BEV raster of both.

    Returns:
        ``(warped (B, C, Hb, Wb), valid (B, 1, Hb, Wb))``; ``valid`` is 1 where the cell's source lies inside
        the previous window (``warped`` is 0 elsewhere).
    """
    if prev_bev.ndim != 4 or tuple(prev_bev.shape[-2:]) != grid.shape:
        raise ValueError(
            f"warp_bev: prev_bev must be (B, C, {grid.shape[0]}, {grid.shape[1]}), got "
            f"{tuple(prev_bev.shape)}"
        )
    b = prev_bev.shape[0]
    if tuple(prev_T_ego.shape) != (b, 4, 4):
        raise ValueError(f"warp_bev: prev_T_ego must be ({b}, 4, 4), got {tuple(prev_T_ego.shape)}")
    hb, wb = grid.shape
    centres = grid.cell_centres(device=prev_bev.device, dtype=prev_bev.dtype).reshape(1, hb * wb, 2)
    ground = torch.cat([centres, torch.zeros_like(centres[..., :1])], -1).expand(b, -1, -1)
    xy_prev = transform_points(prev_T_ego.to(prev_bev.dtype), ground)[..., :2]
    g = grid.metric_to_grid_sample(xy_prev).reshape(b, hb, wb, 2)
    warped = F.grid_sample(prev_bev, g, mode="bilinear", padding_mode="zeros", align_corners=False)
    valid = grid.contains(xy_prev).reshape(b, 1, hb, wb).to(prev_bev.dtype)
    return warped * valid, valid


class BEVTemporalFusion(nn.Module):
    """Fuse the warped previous BEV into the current one (module docstring).

    Args:
        grid: the BEV raster.
        channels: Cb of the BEV features.

    ``forward(bev (B, Cb, Hb, Wb), prev_bev (B, Cb, Hb, Wb), prev_T_ego (B, 4, 4)) -> (B, Cb, Hb, Wb)``:
    ``bev + conv1x1(relu(conv3x3([bev, warped, valid])))``; the 1x1 starts at zero.
    """

    def __init__(self, grid: BevGrid, channels: int) -> None:
        super().__init__()
        check_rig_grid(grid=grid, owner="BEVTemporalFusion")
        self.grid = grid
        self.mix = nn.Conv2d(2 * channels + 1, channels, 3, padding=1)
        self.out = nn.Conv2d(channels, channels, 1)
        nn.init.zeros_(self.out.weight)
        nn.init.zeros_(self.out.bias)

    def forward(self, bev: torch.Tensor, prev_bev: torch.Tensor, prev_T_ego: torch.Tensor) -> torch.Tensor:
        if prev_bev.shape != bev.shape:
            raise ValueError(
                f"BEVTemporalFusion: prev_bev {tuple(prev_bev.shape)} must match bev {tuple(bev.shape)}"
            )
        warped, valid = warp_bev(prev_bev, prev_T_ego, self.grid)
        return bev + self.out(F.relu(self.mix(torch.cat([bev, warped, valid], 1))))
