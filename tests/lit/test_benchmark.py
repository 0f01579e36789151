import numpy as np
import pytest
import torch

from safemap_geo.geometry.bev_grid import BevGrid
from safemap_geo.lit.benchmark import run_benchmark
from safemap_geo.lit.conditions import expand_conditions

CAMS = ["CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_FRONT_LEFT", "CAM_BACK", "CAM_BACK_LEFT", "CAM_BACK_RIGHT"]
GRID = BevGrid()
LINE = np.stack([np.linspace(-20, 20, 10), np.full(10, 2.0)], 1).astype(np.float32)


class _Oracle(torch.nn.Module):
    """Predicts the GT line when the front view is available, a line 10 m off otherwise; records inputs."""

    def __init__(self):
        super().__init__()
        self.w = torch.nn.Parameter(torch.zeros(1))
        self.seen = []

    def forward(self, images, view_mask=None, **calibration):
        self.seen.append((images.clone(), view_mask.clone()))
        b = images.shape[0]
        logits = torch.full((b, 2, 3), -10.0)
        logits[:, 0, 2] = 5.0
        line = torch.as_tensor(LINE)[None].repeat(b, 1, 1)
        line[~view_mask[:, 0], :, 1] += 10.0
        pts = GRID.metric_to_normalized(line)[:, None].expand(b, 2, 10, 2).clone()
        return {"pred_logits": logits, "pred_points": pts}


def _loader(n=4, bs=2):
    batches = []
    for start in range(0, n, bs):
        k = min(bs, n - start)
        batches.append({
            "images": torch.rand(k, 6, 3, 4, 8) + 0.1, "gt_pts": [[LINE] for _ in range(k)],
            "gt_labels": [torch.tensor([2]) for _ in range(k)], "meta": [{"index": start + i} for i in range(k)],
        })
    return batches


def test_scores_each_condition_on_the_same_samples():
    model = _Oracle()
    conds = expand_conditions(["full", "missing:CAM_FRONT", "missing:CAM_BACK", "random:5"], CAMS)
    result = run_benchmark(model, _loader(), conds, CAMS, GRID, top_k=3)
    by = {r["condition"]: r for r in result.rows}
    assert by["full"]["mAP"] == pytest.approx(1.0)
    assert by["missing:CAM_BACK"]["mAP"] == pytest.approx(1.0)
    assert by["missing:CAM_FRONT"]["mAP"] == pytest.approx(0.0)
    assert 0.0 <= by["random:5"]["mAP"] <= 1.0
    assert all(r["num_samples"] == 4 for r in result.rows)
    assert result.keys == [0, 1, 2, 3]
    # missing views reach the model black and marked False
    for images, mask in model.seen:
        assert (images[~mask] == 0).all() and (images[mask] > 0).all()
    assert not model.training


def test_a_sample_without_any_view_predicts_nothing(monkeypatch):
    import safemap_geo.lit.benchmark as bm

    def no_views(cond, images, names, keys, seed=0, split="val", corruption=None):
        mask = torch.ones(images.shape[:2], dtype=torch.bool)
        mask[0] = False
        return images * mask[:, :, None, None, None], mask

    monkeypatch.setattr(bm, "condition_inputs", no_views)
    model = _Oracle()
    result = run_benchmark(model, _loader(2, 2), expand_conditions(["full"], CAMS), CAMS, GRID)
    assert len(result.predictions["full"][0]["pts"]) == 0
    assert len(result.predictions["full"][1]["pts"]) > 0
    assert model.seen[0][0].shape[0] == 1  # only the sample with views was run


def test_bad_arguments():
    with pytest.raises(ValueError, match="no conditions"):
        run_benchmark(_Oracle(), _loader(), [], CAMS, GRID)
    with pytest.raises(ValueError, match="max_batches"):
        run_benchmark(_Oracle(), _loader(), expand_conditions(["full"], CAMS), CAMS, GRID, max_batches=0)
    with pytest.raises(ValueError, match="no samples"):
        run_benchmark(_Oracle(), [], expand_conditions(["full"], CAMS), CAMS, GRID)
