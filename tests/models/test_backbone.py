"""Tests of safemap_geo.models.backbone."""

from __future__ import annotations

import pytest
import torch

from safemap_geo.models.backbone import BasicBlock, PVNeck, ResNetLite, make_norm


def test_resnet_lite_strides_channels_and_gradients():
    torch.manual_seed(0)
    net = ResNetLite(widths=(8, 16, 32), blocks=(1, 1, 2))
    x = torch.rand(2, 3, 64, 96, requires_grad=True)
    feats = net(x)
    assert net.strides == (4, 8, 16)
    assert [tuple(f.shape) for f in feats] == [(2, 8, 16, 24), (2, 16, 8, 12), (2, 32, 4, 6)]
    feats[-1].sum().backward()
    assert x.grad.abs().sum() > 0


def test_stage_zero_may_be_empty_but_later_stages_may_not():
    net = ResNetLite(widths=(8, 16), blocks=(0, 1))
    assert len(net.stages[0]) == 0
    assert net(torch.rand(1, 3, 32, 32))[0].shape == (1, 8, 8, 8)
    with pytest.raises(ValueError, match="blocks"):
        ResNetLite(widths=(8, 16), blocks=(1, 0))


@pytest.mark.parametrize("out_stride, levels, size", [(16, 1, (4, 6)), (8, 2, (8, 12)), (8, 1, (8, 12))])
def test_neck_output_size(out_stride, levels, size):
    net = ResNetLite(widths=(8, 16, 32), blocks=(1, 1, 1))
    neck = PVNeck(net.widths, net.strides, out_channels=12, out_stride=out_stride, num_levels=levels)
    out = neck(net(torch.rand(2, 3, 64, 96)))
    assert out.shape == (2, 12, *size)
    assert len(neck.laterals) == levels


def test_neck_fuses_the_coarser_level():
    torch.manual_seed(0)
    net = ResNetLite(widths=(8, 16, 32), blocks=(1, 1, 1)).eval()
    neck = PVNeck(net.widths, net.strides, 12, out_stride=8, num_levels=2).eval()
    feats = net(torch.rand(1, 3, 64, 96))
    base = neck(feats)
    changed = list(feats)
    changed[2] = feats[2] + 1.0
    assert not torch.allclose(neck(changed), base)
    with pytest.raises(ValueError, match="out_stride"):
        PVNeck(net.widths, net.strides, 12, out_stride=32)


def test_basic_block_starts_as_identity_and_norms():
    block = BasicBlock(8, 8).eval()
    x = torch.rand(1, 8, 5, 5)
    assert torch.allclose(block(x), x)  # zero-initialised last norm, ReLU of a non-negative input
    assert isinstance(make_norm("gn", 12), torch.nn.GroupNorm)
    with pytest.raises(ValueError, match="norm"):
        make_norm("ln", 8)
