"""A small ResNet-style CNN (no pretrained weights) and an FPN-lite neck giving one perspective-view level.

Spatial sizes: every stride-2 stage uses 3x3 convolutions with padding 1, so a side of length ``L`` becomes
``ceil(L / 2)``; for image sides divisible by the output stride the feature map covers the image exactly,
which is what :mod:`safemap_geo.geometry.lift` assumes (``stride = W / w``).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager

import torch
import torch.nn.functional as F
from torch import nn

__all__ = [
    "BATCH_NORMS",
    "BasicBlock",
    "ConvNormAct",
    "PVNeck",
    "ResNetLite",
    "frozen_norm_statistics",
    "make_norm",
]

#: the normalisation layers that take statistics over the batch in training mode
BATCH_NORMS = (nn.BatchNorm1d, nn.BatchNorm2d, nn.BatchNorm3d, nn.SyncBatchNorm)


def make_norm(kind: str, channels: int) -> nn.Module:
    """``"bn"`` -> BatchNorm2d, ``"gn"`` -> GroupNorm (8 groups, or fewer when ``channels`` is small)."""
    if kind == "bn":
        return nn.BatchNorm2d(channels)
    if kind == "gn":
        groups = next(g for g in (8, 4, 2, 1) if channels % g == 0)
        return nn.GroupNorm(groups, channels)
    raise ValueError(f"norm must be 'bn' or 'gn', got {kind!r}")


@contextmanager
def frozen_norm_statistics(*modules: nn.Module) -> Iterator[None]:
    """Inside the block, every batch-normalisation layer of ``modules`` in training mode runs in evaluation
    mode: it normalises with its running statistics and updates no buffer. The layers are back in training
    mode afterwards (also on an exception); the other modules' modes are untouched."""
    layers = [m for part in modules for m in part.modules() if isinstance(m, BATCH_NORMS) and m.training]
    for m in layers:
        m.train(False)
    try:
        yield
    finally:
        for m in layers:
            m.train(True)


class ConvNormAct(nn.Sequential):
    """Conv2d (no bias) + norm + ReLU (``act=False``: no ReLU)."""

    def __init__(
        self, cin: int, cout: int, k: int = 3, stride: int = 1, norm: str = "bn", act: bool = True
    ) -> None:
        layers: list[nn.Module] = [nn.Conv2d(cin, cout, k, stride, k // 2, bias=False), make_norm(norm, cout)]
        if act:
            layers.append(nn.ReLU(inplace=True))
        super().__init__(*layers)


class BasicBlock(nn.Module):
    """ResNet basic block: two 3x3 convs with a residual; a 1x1 projection when stride or width change.

    Args: cin, cout: channels; stride: 1 or 2 (on the first conv); norm: ``"bn"`` | ``"gn"``.
    """

    def __init__(self, cin: int, cout: int, stride: int = 1, norm: str = "bn") -> None:
        super().__init__()
        self.conv1 = ConvNormAct(cin, cout, 3, stride, norm)
        self.conv2 = ConvNormAct(cout, cout, 3, 1, norm, act=False)
        self.short = (
            None if stride == 1 and cin == cout else ConvNormAct(cin, cout, 1, stride, norm, act=False)
        )
        nn.init.zeros_(self.conv2[1].weight)  # zero-init the last norm: each block starts as the identity

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, cin, H, W) -> (B, cout, H / stride, W / stride)."""
        identity = x if self.short is None else self.short(x)
        return F.relu(self.conv2(self.conv1(x)) + identity)


class ResNetLite(nn.Module):
    """Stem (two stride-2 3x3 convs, stride 4) and residual stages, each after the first halving the size.

    Args:
        widths: channels of the stages; stage ``i`` has stride ``4 * 2**i`` (default (32, 64, 128): 4, 8, 16).
        blocks: basic blocks per stage (the first of each stage after the first has stride 2, so those stages
            need >= 1; stage 0 may have 0: its output is then the stem's).
        stem_channels: channels of the first stem conv (the second has ``widths[0]``).
        in_channels: image channels.
        norm: ``"bn"`` | ``"gn"``.

    ``forward(x (B, 3, H, W)) -> list`` of the stage outputs (B, widths[i], H / s_i, W / s_i).
    """

    def __init__(
        self,
        widths: Sequence[int] = (32, 64, 128),
        blocks: Sequence[int] = (1, 1, 1),
        stem_channels: int = 16,
        in_channels: int = 3,
        norm: str = "bn",
    ) -> None:
        super().__init__()
        if len(widths) != len(blocks) or len(widths) == 0:
            raise ValueError(
                f"widths and blocks must be non-empty and of equal length, got {widths} and {blocks}"
            )
        self.widths = tuple(int(w) for w in widths)
        self.strides = tuple(4 * 2**i for i in range(len(widths)))
        self.stem = nn.Sequential(
            ConvNormAct(in_channels, stem_channels, 3, 2, norm),
            ConvNormAct(stem_channels, self.widths[0], 3, 2, norm),
        )
        if any(int(n) < 1 for n in blocks[1:]) or int(blocks[0]) < 0:
            raise ValueError(f"blocks must be >= 1 per stage (>= 0 for the first), got {tuple(blocks)}")
        stages, cin = [], self.widths[0]
        for i, (w, n) in enumerate(zip(self.widths, blocks)):
            layers = [BasicBlock(cin, w, 2, norm)] if i > 0 else []
            layers += [BasicBlock(w, w, 1, norm) for _ in range(int(n) - (1 if i > 0 else 0))]
            stages.append(nn.Sequential(*layers))
            cin = w
        self.stages = nn.ModuleList(stages)
        for mod in self.modules():
            if isinstance(mod, nn.Conv2d):
                nn.init.kaiming_normal_(mod.weight, mode="fan_out", nonlinearity="relu")

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        x = self.stem(x)
        feats = []
        for stage in self.stages:
            x = stage(x)
            feats.append(x)
        return feats


class PVNeck(nn.Module):
    """FPN-lite: 1x1 laterals of the used levels, top-down sum to the finest used level, one 3x3 conv.

    Args:
        in_channels: channels of every backbone level.
        strides: strides of every backbone level.
        out_channels: C of the perspective-view features.
        out_stride: stride of the output, one of ``strides``.
        num_levels: how many levels (the output one and the coarser ones) are fused, 1 or 2 (or more).
        norm: ``"bn"`` | ``"gn"``.

    ``forward(feats list) -> (B, out_channels, H / out_stride, W / out_stride)``.
    """

    def __init__(
        self,
        in_channels: Sequence[int],
        strides: Sequence[int],
        out_channels: int = 64,
        out_stride: int = 16,
        num_levels: int = 2,
        norm: str = "bn",
    ) -> None:
        super().__init__()
        strides = tuple(strides)
        if out_stride not in strides:
            raise ValueError(f"out_stride {out_stride} is not a backbone stride {strides}")
        first = strides.index(out_stride)
        self.levels = list(range(first, min(first + max(int(num_levels), 1), len(strides))))
        self.laterals = nn.ModuleList([nn.Conv2d(in_channels[i], out_channels, 1) for i in self.levels])
        self.out = ConvNormAct(out_channels, out_channels, 3, 1, norm)

    def forward(self, feats: Sequence[torch.Tensor]) -> torch.Tensor:
        x = self.laterals[-1](feats[self.levels[-1]])
        for lat, i in zip(reversed(self.laterals[:-1]), reversed(self.levels[:-1])):
            y = lat(feats[i])
            x = y + F.interpolate(x, size=y.shape[-2:], mode="bilinear", align_corners=False)
        return self.out(x)
