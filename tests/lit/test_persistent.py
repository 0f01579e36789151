"""Persistent camera failures: conditions, training-time masking and the benchmark on sequence batches."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from safemap_geo.geometry import BevGrid
from safemap_geo.lit.benchmark import run_benchmark
from safemap_geo.lit.conditions import condition_inputs, expand_conditions, parse_condition
from safemap_geo.lit.view_masking import ViewMasking, previous_inputs

NAMES = ("CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_FRONT_LEFT", "CAM_BACK", "CAM_BACK_LEFT", "CAM_BACK_RIGHT")


def test_parse_and_expand_persistent_conditions():
    c = parse_condition("persistent:CAM_BACK", NAMES)
    assert c.kind == "persistent" and c.persistent and str(c) == "persistent:CAM_BACK"
    r = parse_condition("persistent-random:2", NAMES)
    assert r.persistent and str(r) == "persistent-random:2"
    assert not parse_condition("missing:CAM_BACK", NAMES).persistent
    assert [str(x) for x in expand_conditions(["persistent"], NAMES)] == [f"persistent:{n}" for n in NAMES]
    with pytest.raises(ValueError, match="unknown camera"):
        parse_condition("persistent:CAM_ROOF", NAMES)
    with pytest.raises(ValueError, match="k must lie"):
        parse_condition("persistent-random:6", NAMES)


def test_persistent_random_uses_the_random_combination():
    images = torch.rand(4, 6, 3, 8, 8)
    _, a = condition_inputs(parse_condition("random:2", NAMES), images, NAMES, [0, 1, 2, 3], seed=3)
    _, b = condition_inputs(
        parse_condition("persistent-random:2", NAMES), images, NAMES, [0, 1, 2, 3], seed=3
    )
    assert torch.equal(a, b) and int((~a).sum()) == 8


def _seq_batch(b=2, t=2):
    g = torch.Generator().manual_seed(0)
    return {
        "prev_images": torch.rand(b, t, 6, 3, 8, 8, generator=g) + 0.1,
        "prev_T_ego": torch.eye(4).expand(b, t, 4, 4).clone(),
    }


def test_previous_inputs_persistent_and_per_frame():
    batch = _seq_batch()
    mask = torch.ones(2, 6, dtype=torch.bool)
    mask[0, 3] = False
    prev = previous_inputs(batch, mask, persistent=True)
    assert prev.view_mask.shape == (2, 2, 6)
    assert not bool(prev.view_mask[0, :, 3].any()) and bool(prev.view_mask[1].all())
    assert float(prev.images[0, :, 3].abs().max()) == 0.0  # never leaks
    assert float(prev.images[0, :, 2].abs().min()) > 0.0
    assert bool(previous_inputs(batch, mask, persistent=False).view_mask.all())
    assert previous_inputs({"images": None}, mask, persistent=True) is None
    with pytest.raises(ValueError, match="view_mask must be"):
        previous_inputs(batch, mask[:, :5], persistent=True)


def test_view_masking_persistent_option():
    assert ViewMasking(prob=1.0).persistent
    assert not ViewMasking(prob=1.0, persistent=False).persistent


class _Recorder(nn.Module):
    """A stand-in map model that records what it is given and predicts nothing useful."""

    def __init__(self):
        super().__init__()
        self.w = nn.Parameter(torch.zeros(()))
        self.calls = []

    def forward(self, images, view_mask=None, prev=None):
        self.calls.append((view_mask.clone(), None if prev is None else prev.view_mask.clone()))
        b = images.shape[0]
        return {"pred_logits": torch.zeros(b, 2, 3) + self.w, "pred_points": torch.rand(b, 2, 5, 2)}


def test_benchmark_passes_previous_frames_per_condition():
    import numpy as np

    batch = {
        **_seq_batch(),
        "images": torch.rand(2, 6, 3, 8, 8),
        "meta": [{"index": 0}, {"index": 1}],
        "gt_pts": [[np.zeros((2, 2), np.float32)], [np.zeros((2, 2), np.float32)]],
        "gt_labels": [torch.zeros(1, dtype=torch.long), torch.zeros(1, dtype=torch.long)],
    }
    model = _Recorder()
    conds = expand_conditions(["missing:CAM_BACK", "persistent:CAM_BACK"], NAMES)
    run_benchmark(model, [batch], conds, NAMES, BevGrid(resolution=3.0))
    (m_missing, p_missing), (m_pers, p_pers) = model.calls
    back = NAMES.index("CAM_BACK")
    assert not bool(m_missing[:, back].any()) and not bool(m_pers[:, back].any())
    assert bool(p_missing.all())  # per-frame failure: the previous frames still have the camera
    assert not bool(p_pers[:, :, back].any()) and int((~p_pers).sum()) == 4
