import numpy as np
import pytest
import torch

from safemap_geo.geometry.bev_grid import BevGrid
from safemap_geo.lit.metrics import decode_outputs, ground_truth, sample_keys, score

GRID = BevGrid()


def test_decode_outputs_top_k_in_metres():
    logits = torch.full((1, 4, 3), -10.0)
    logits[0, 2, 1] = 5.0
    points = torch.zeros(1, 4, 5, 2)
    points[0, 2] = torch.tensor([[0.5, 0.5]] * 5)
    points[0, 2, :, 0] = torch.linspace(0.5, 1.0, 5)
    preds = decode_outputs({"pred_logits": logits, "pred_points": points}, GRID, top_k=3)
    assert len(preds) == 1 and preds[0]["pts"].shape == (3, 5, 2)
    best = preds[0]
    assert best["labels"][0] == 1 and best["scores"][0] == pytest.approx(
        torch.sigmoid(torch.tensor(5.0)).item()
    )
    np.testing.assert_allclose(
        best["pts"][0][:, 0], np.linspace(0.0, 30.0, 5), atol=1e-5
    )  # x_n 0.5..1 -> 0..30 m
    np.testing.assert_allclose(best["pts"][0][:, 1], 0.0, atol=1e-5)


def test_decode_outputs_shape_error():
    with pytest.raises(ValueError, match="pred_points"):
        decode_outputs({"pred_logits": torch.zeros(1, 4, 3), "pred_points": torch.zeros(1, 5, 2)}, GRID)


def test_perfect_predictions_score_one_and_keys():
    line = np.stack([np.linspace(-20, 20, 10), np.full(10, 2.0)], 1).astype(np.float32)
    batch = {"gt_pts": [[line]], "gt_labels": [torch.tensor([2])], "meta": [{"index": 7}]}
    gts = ground_truth(batch)
    assert gts[0]["labels"].tolist() == [2]
    preds = [{"pts": [line], "labels": np.array([2]), "scores": np.array([0.9])}]
    result = score(preds, gts)
    assert result["AP"]["boundary"] == pytest.approx(1.0) and result["mAP"] == pytest.approx(1.0)
    assert sample_keys(batch) == [7]
    assert sample_keys({"gt_labels": [0, 1], "meta": [{}, {}]}, fallback_offset="x") == [("x", 0), ("x", 1)]
    with pytest.raises(ValueError, match="2 predictions for 1 samples"):
        score(preds * 2, gts)


def test_sample_scenes_are_the_real_scene_or_the_sample_itself():
    from safemap_geo.lit.metrics import sample_scenes

    batch = {"meta": [{"index": 4, "scene": "scene-0061"}, {"index": 5, "scene": "scene-0061"}, {"index": 9}]}
    assert sample_scenes(batch, [4, 5, 9]) == ["scene-0061", "scene-0061", "9"]
    assert sample_scenes({}, [0, 1]) == ["0", "1"]
