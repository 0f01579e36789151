"""Tests of safemap_geo.models.temporal and safemap_geo.models.gpvr_variants."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tiny_models import GPVR_TINY

from safemap_geo.data.synthroad.sequence import pose_matrix
from safemap_geo.geometry import BevGrid
from safemap_geo.geometry.projection import project_points
from safemap_geo.models.gpvr import GPVR
from safemap_geo.models.gpvr_variants import (
    RefinedGPVR,
    TemporalGPVR,
    build_gpvr,
    previous_frame_reference,
    ray_points,
)
from safemap_geo.models.maptr import MapTRLite
from safemap_geo.models.temporal import BEVTemporalFusion, TemporalInputs, check_temporal_inputs, warp_bev


def _pose(x, y, yaw, b=1):
    return torch.from_numpy(np.linalg.inv(pose_matrix(x, y, yaw))).float()[None].expand(b, 4, 4).clone()


def _prev(b=2, t=1, x=-4.0, seed=1):
    g = torch.Generator().manual_seed(seed)
    return TemporalInputs(
        torch.rand(b, t, 6, 3, 32, 96, generator=g),
        torch.ones(b, t, 6, dtype=torch.bool),
        _pose(x, 0.0, 0.0, b)[:, None].expand(b, t, 4, 4).clone(),
    )


# ------------------------------------------------------------------ warp_bev
def test_warp_bev_identity_and_shift():
    grid = BevGrid(resolution=1.0)  # 60 x 30 cells
    bev = torch.randn(1, 3, *grid.shape)
    warped, valid = warp_bev(bev, torch.eye(4)[None], grid)
    torch.testing.assert_close(warped, bev, atol=1e-4, rtol=0)
    assert bool(valid.all())
    # ego drove 2 m forward since the previous frame: prev_T_ego translates current points by +2 m in x;
    # the current cell at x lies where the previous raster had x + 2, i.e. two rows nearer the front
    warped, valid = warp_bev(bev, _pose(-2.0, 0.0, 0.0), grid)
    torch.testing.assert_close(warped[..., 2:, :], bev[..., :-2, :], atol=1e-4, rtol=0)
    assert not bool(valid[..., :2, :].any()) and bool(valid[..., 2:, :].all())
    assert float(warped[..., :2, :].abs().max()) == 0.0


def test_warp_bev_rotation_matches_point_transform():
    grid = BevGrid(resolution=1.0)
    pose = _pose(-3.0, 1.0, 0.2)
    # a raster that is the metric x coordinate of each cell in the previous frame
    xy = grid.cell_centres()
    bev = xy.permute(2, 0, 1)[None].clone()
    warped, valid = warp_bev(bev, pose, grid)
    pts = torch.cat([xy.reshape(-1, 2), torch.zeros(xy.numel() // 2, 1), torch.ones(xy.numel() // 2, 1)], 1)
    expect = (pts @ pose[0].T)[:, :2].reshape(*grid.shape, 2).permute(2, 0, 1)
    # bilinear interpolation of a linear function is exact where the source lies a cell inside the window
    inner = BevGrid((-29.0, 29.0), (-14.0, 14.0), 1.0).contains(expect.permute(1, 2, 0))
    assert bool((valid[0, 0][inner] > 0).all()) and int(inner.sum()) > 1000
    torch.testing.assert_close(warped[0][:, inner], expect[:, inner], atol=1e-3, rtol=0)


def test_warp_bev_bad_shapes(grid):
    with pytest.raises(ValueError, match="prev_bev must be"):
        warp_bev(torch.zeros(1, 2, 3, 3), torch.eye(4)[None], grid)
    with pytest.raises(ValueError, match="prev_T_ego must be"):
        warp_bev(torch.zeros(2, 2, *grid.shape), torch.eye(4)[None], grid)


def test_fusion_starts_as_identity_and_learns(grid):
    fusion = BEVTemporalFusion(grid, 4)
    bev, prev = torch.randn(2, 4, *grid.shape), torch.randn(2, 4, *grid.shape)
    out = fusion(bev, prev, torch.eye(4)[None].expand(2, 4, 4))
    assert torch.equal(out, bev)
    out.sum().backward()
    assert fusion.out.weight.grad.abs().sum() > 0


def test_check_temporal_inputs(rig):
    images = torch.rand(2, 6, 3, 32, 96)
    prev = _prev()
    assert check_temporal_inputs(prev, images).images.shape == (2, 1, 6, 3, 32, 96)
    with pytest.raises(ValueError, match="prev.images"):
        check_temporal_inputs(prev._replace(images=prev.images[:1]), images)
    with pytest.raises(ValueError, match="view_mask"):
        check_temporal_inputs(prev._replace(view_mask=prev.view_mask.int()), images)
    with pytest.raises(ValueError, match="NaN or inf"):
        bad = prev.prev_T_ego.clone()
        bad[0, 0, 0, 0] = float("nan")
        check_temporal_inputs(prev._replace(prev_T_ego=bad), images)


# ------------------------------------------------------------------ models with fusion
def test_maptr_temporal_fusion_uses_the_previous_frame(tiny_model):
    model = tiny_model("baseline", temporal_fusion=True).eval()
    x = torch.rand(2, 6, 3, 32, 96)
    with torch.no_grad():
        ref = model(x)
        same = model(x, prev=_prev())  # zero-initialised fusion: the single-frame output
        assert torch.allclose(same["pred_logits"], ref["pred_logits"], atol=1e-6)
        torch.nn.init.normal_(model.temporal.out.weight, std=0.1)
        a, b = model(x, prev=_prev(seed=1)), model(x, prev=_prev(seed=2))
    assert not torch.allclose(a["bev"], b["bev"])
    # a model without fusion ignores prev
    plain = tiny_model("baseline").eval()
    with torch.no_grad():
        assert torch.equal(plain(x)["pred_logits"], plain(x, prev=_prev(seed=3))["pred_logits"])


def test_naive_masking_lifts_the_black_image(tiny_model):
    informed = tiny_model("baseline").eval()
    naive = tiny_model("baseline", masking_style="naive").eval()
    naive.load_state_dict(informed.state_dict())
    x = torch.rand(1, 6, 3, 32, 96)
    mask = torch.ones(1, 6, dtype=torch.bool)
    mask[0, 0] = False
    black = x.clone()
    black[:, 0] = 0
    with torch.no_grad():
        # naive == the informed model fed the black image as if it were a real view
        torch.testing.assert_close(naive(x, mask)["bev"], informed(black)["bev"])
        assert not torch.allclose(informed(x, mask)["bev"], informed(black)["bev"])
        torch.testing.assert_close(naive(x)["bev"], informed(x)["bev"])
    with pytest.raises(ValueError, match="masking_style"):
        tiny_model("baseline", masking_style="blind")


def test_safemap_naive_maskaug_training_reads_black_features(tiny_model):
    model = tiny_model(
        "safemap",
        gpvr={"enabled": False},
        dbevc={"enabled": True},
        masking_style="naive",
        shared_pv=True,
        norm="gn",
    ).train()
    x = torch.rand(1, 6, 3, 32, 96)
    mask = torch.ones(1, 6, dtype=torch.bool)
    mask[0, 2] = False
    black = x.clone()
    black[:, 2] = 0
    out = model(x, mask)
    with torch.no_grad():
        ref = MapTRLite.forward(model, black)  # the black view lifted like a real one
    torch.testing.assert_close(out["bev"], ref["bev"])


# ------------------------------------------------------------------ G-PVR variants
def test_ray_points_end_on_the_ground(rig):
    rays = torch.nn.functional.normalize(
        torch.tensor([[[0.0, 0.0, -1.0], [1.0, 0.0, 0.0]]]).expand(6, 2, 3), dim=-1
    )
    pts = ray_points(rig, rays, [1.0, 100.0])
    c = rig.centres
    # a ray straight down is cut at the ground (z = 0); a horizontal ray keeps its depths
    torch.testing.assert_close(pts[:, 0, 1, 2], torch.zeros(6), atol=1e-5, rtol=0)
    torch.testing.assert_close(pts[:, 1, 1], c + torch.tensor([100.0, 0.0, 0.0]))


def test_previous_frame_reference_finds_the_camera_that_saw_the_ground(rig):
    # a ground point 8 m ahead: seen by the front camera now; after the ego moved 6 m forward from t-1 it was
    # 14 m ahead at t-1, again in the front camera; with the front camera unavailable nobody saw it
    pts = torch.tensor([8.0, 0.0, 0.0]).reshape(1, 1, 1, 3)
    pose = _pose(-6.0, 0.0, 0.0)
    ref, hit = previous_frame_reference(pts, pose, rig, torch.ones(1, 6, dtype=torch.bool))
    assert bool(hit.all())
    front = rig.index("CAM_FRONT")
    proj = project_points(torch.tensor([[14.0, 0.0, 0.0]]), rig)
    u, v = proj.uv[front, 0]
    w_img, h_img = rig.image_size[1], rig.image_size[0]
    expect = torch.tensor([(front * w_img + u + 0.5) / (6 * w_img) * 2 - 1, (v + 0.5) / h_img * 2 - 1])
    torch.testing.assert_close(ref[0, 0, 0], expect, atol=1e-4, rtol=0)
    avail = torch.ones(1, 6, dtype=torch.bool)
    avail[0, front] = False
    ref, hit = previous_frame_reference(pts, pose, rig, avail)
    assert not bool(hit.any()) and bool((ref == -2.0).all())


def test_build_gpvr_classes(rig):
    assert type(build_gpvr(rig, 16, (2, 6), **GPVR_TINY)) is GPVR
    assert type(build_gpvr(rig, 16, (2, 6), refine_sampling=True, **GPVR_TINY)) is RefinedGPVR
    assert type(build_gpvr(rig, 16, (2, 6), temporal=True, sampler="ray", **GPVR_TINY)) is TemporalGPVR
    with pytest.raises(ValueError, match="mean sampler"):
        build_gpvr(rig, 16, (2, 6), temporal=True, sampler="mean")
    with pytest.raises(ValueError, match="depth_range"):
        build_gpvr(rig, 16, (2, 6), temporal=True, depth_range=(5.0, 1.0), **GPVR_TINY)


@pytest.mark.parametrize("blocks", [1, 2, 4])
def test_refined_gpvr_blocks_resample(rig, blocks):
    torch.manual_seed(0)
    g = RefinedGPVR(rig, 16, (2, 6), sampler="ray", num_points=4, num_heads=2, num_blocks=blocks)
    assert len(g.block_attention) == blocks - 1
    pv = torch.randn(2, 6, 16, 2, 6)
    mask = torch.ones(2, 6, dtype=torch.bool)
    mask[0, 0] = mask[1, 3] = False
    rec = g(pv, mask)
    assert rec.features.shape == (2, 16, 2, 6)
    rec.features.sum().backward()
    for attn in g.block_attention:  # the later blocks' offsets learn from the updated queries
        assert attn.sampling_offsets.weight.grad.abs().sum() > 0
    g.eval()
    with torch.no_grad():  # the cached inference plan gives the training-mode result
        torch.testing.assert_close(g(pv, mask).features, rec.features.detach(), atol=1e-4, rtol=1e-4)


def test_temporal_gpvr_reads_the_previous_frame(rig):
    torch.manual_seed(0)
    g = TemporalGPVR(rig, 16, (2, 6), sampler="ray", num_points=4, num_heads=2, num_blocks=1)
    torch.nn.init.normal_(g.prev_attention.output_proj.weight, std=0.1)
    pv = torch.randn(1, 6, 16, 2, 6)
    mask = torch.ones(1, 6, dtype=torch.bool)
    mask[0, rig.index("CAM_FRONT")] = False
    pose = _pose(-6.0, 0.0, 0.0)
    prev_a, prev_b = torch.randn(1, 6, 16, 2, 6), torch.randn(1, 6, 16, 2, 6)
    a = g(pv, mask, prev=(prev_a, mask, pose)).features
    assert 0.0 < g.last_hit_fraction < 1.0  # the side cameras of t-1 saw part of the front wedge
    b = g(pv, mask, prev=(prev_b, mask, pose)).features
    assert not torch.allclose(a, b)
    single = g(pv, mask).features
    # the previous frame's features of the missing camera itself are never read (persistent failure)
    prev_c = prev_a.clone()
    prev_c[0, rig.index("CAM_FRONT")] = 1e3
    torch.testing.assert_close(g(pv, mask, prev=(prev_c, mask, pose)).features, a)
    assert not torch.allclose(a, single)


def test_safemap_temporal_gpvr_and_fusion_train(tiny_model):
    model = tiny_model(
        "safemap", gpvr={"sampler": "ray", "temporal": True}, temporal_fusion=True, shared_pv=True, norm="gn"
    ).train()
    x = torch.rand(2, 6, 3, 32, 96)
    mask = torch.ones(2, 6, dtype=torch.bool)
    mask[:, 0] = False
    prev = _prev()
    prev = prev._replace(view_mask=mask[:, None].clone())
    out = model(x, mask, prev=prev)
    loss = out["pred_logits"].sum() + sum(out["aux_losses"].values())
    loss.backward()
    assert model.gpvr.prev_attention.output_proj.weight.grad.abs().sum() > 0
    assert model.temporal.out.weight.grad.abs().sum() > 0
    assert model.uses_previous
    model.eval()
    with torch.no_grad():
        assert model(x, mask, prev=prev)["pred_logits"].shape == (2, 4, 3)


def test_temporal_frame_selects_the_previous_key_frame(tiny_model):
    model = tiny_model("baseline", temporal_fusion=True, temporal_frame=2).eval()
    x = torch.rand(2, 6, 3, 32, 96)
    prev = _prev(t=2)
    state = model.previous_frame(prev, x)
    with torch.no_grad():
        expect = model.extract_pv(prev.images[:, 1], prev.view_mask[:, 1])
    torch.testing.assert_close(state.pv, expect)
    torch.testing.assert_close(model.previous_view_mask(prev.view_mask), prev.view_mask[:, 1])
    with pytest.raises(ValueError, match="temporal_frame=2 but the input has 1"):
        model.previous_view_mask(prev.view_mask[:, :1])
    with pytest.raises(ValueError, match="temporal_frame=2 but the input has 1"):
        model.previous_frame(_prev(t=1), x)
    with pytest.raises(ValueError, match="temporal_frame"):
        tiny_model("baseline", temporal_frame=0)
