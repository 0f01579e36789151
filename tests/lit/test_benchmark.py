import numpy as np
import pytest
import torch
from tiny_models import TINY, images_only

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
        batches.append(
            {
                "images": torch.rand(k, 6, 3, 4, 8) + 0.1,
                "gt_pts": [[LINE] for _ in range(k)],
                "gt_labels": [torch.tensor([2]) for _ in range(k)],
                "meta": [{"index": start + i} for i in range(k)],
            }
        )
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


@pytest.mark.parametrize("kind,condition_batch", [("maptr", 32), ("safemap", 32), ("safemap", 2)])
def test_view_conditions_sharing_one_feature_extraction_score_as_from_the_images(kind, condition_batch):
    from safemap_geo.geometry import CameraRig
    from safemap_geo.models import MapTRLite
    from safemap_geo.models.abilities import abilities_of
    from safemap_geo.models.safemap import SafeMap

    rig, grid = CameraRig.nuscenes((32, 96)).to(dtype=torch.float32), BevGrid(resolution=3.0)
    torch.manual_seed(0)
    model = (
        MapTRLite(rig, grid, **TINY)
        if kind == "maptr"
        else SafeMap(rig, grid, gpvr=dict(num_points=4, num_heads=2, num_blocks=1), **TINY)
    )
    assert abilities_of(model).shared_features and not abilities_of(images_only(model)).shared_features
    g = torch.Generator().manual_seed(1)
    loader = [
        {
            "images": torch.rand(2, 6, 3, 32, 96, generator=g),
            "gt_pts": [[LINE], [LINE]],
            "gt_labels": [torch.tensor([2])] * 2,
            "meta": [{"index": 0}, {"index": 1}],
        }
    ]
    conds = expand_conditions(["full", "missing", "random:2"], rig.names)
    shared = run_benchmark(model, loader, conds, rig.names, grid, top_k=5, condition_batch=condition_batch)
    direct = run_benchmark(images_only(model), loader, conds, rig.names, grid, top_k=5)
    for name in map(str, conds):
        for a, b in zip(shared.predictions[name], direct.predictions[name]):
            np.testing.assert_allclose(np.asarray(a["scores"]), np.asarray(b["scores"]), atol=1e-5)
            np.testing.assert_allclose(np.asarray(a["pts"]), np.asarray(b["pts"]), atol=1e-4)


def test_masked_features_takes_the_blank_view_where_masked():
    from safemap_geo.lit.benchmark import masked_features

    complete, blank = torch.ones(2, 3, 4, 1, 1), torch.full((1, 1, 4, 1, 1), 7.0)
    mask = torch.tensor([[True, False, True], [True, True, True]])
    out = masked_features(complete, blank, mask)
    assert (out[0, 1] == 7).all() and (out[0, 0] == 1).all() and (out[1] == 1).all()
    complete[1] = 2.0  # two conditions stacked: row j masks sample j % B
    stacked = masked_features(complete, blank, torch.cat([mask, ~mask]))
    assert stacked.shape == (4, 3, 4, 1, 1)
    assert [float(stacked[j, v, 0, 0, 0]) for j in range(4) for v in range(3)] == [
        *(1, 7, 1),
        *(2, 2, 2),
        *(7, 1, 7),
        *(7, 7, 7),
    ]
    with pytest.raises(ValueError, match="bool mask"):
        masked_features(complete, blank, mask.float())
    with pytest.raises(ValueError, match=r"\(k x B, N\) bool mask"):
        masked_features(complete, blank, mask[:1])


class _ImagesOnlyWithPrevious(torch.nn.Module):
    """A sequence model without ``forward_pv``: run_benchmark then feeds it the images of both frames."""

    def __init__(self, model):
        super().__init__()
        self.model = model

    def forward(self, images, view_mask=None, prev=None):
        return self.model(images, view_mask=view_mask, prev=prev)


def _sequence_batch(prev_images_seed=2):
    from safemap_geo.data.synthroad.sequence import pose_matrix

    g = torch.Generator().manual_seed(1)
    images = torch.rand(2, 6, 3, 32, 96, generator=g)
    prev_images = torch.rand(2, 1, 6, 3, 32, 96, generator=torch.Generator().manual_seed(prev_images_seed))
    pose = torch.from_numpy(np.linalg.inv(pose_matrix(-4.0, 0.5, 0.05))).float()
    return {
        "images": images,
        "prev_images": prev_images,
        "prev_T_ego": pose[None, None].expand(2, 1, 4, 4).clone(),
        "gt_pts": [[LINE], [LINE]],
        "gt_labels": [torch.tensor([2])] * 2,
        "meta": [{"index": 0}, {"index": 1}],
    }


@pytest.mark.parametrize("kind,condition_batch", [("fusion", 32), ("temporal-ray", 32), ("temporal-ray", 2)])
def test_sequence_conditions_sharing_the_previous_frame_score_as_from_the_images(kind, condition_batch):
    from safemap_geo.geometry import CameraRig
    from safemap_geo.models import MapTRLite
    from safemap_geo.models.safemap import SafeMap

    rig, grid = CameraRig.nuscenes((32, 96)).to(dtype=torch.float32), BevGrid(resolution=3.0)
    torch.manual_seed(0)
    if kind == "fusion":
        model = MapTRLite(rig, grid, temporal_fusion=True, **TINY)
        starts_at_zero = [model.temporal.out.weight]
    else:
        gpvr = dict(num_points=4, num_heads=2, num_blocks=1, sampler="ray", temporal=True)
        model = SafeMap(rig, grid, gpvr=gpvr, temporal_fusion=True, **TINY)
        starts_at_zero = [model.temporal.out.weight, model.gpvr.prev_attention.output_proj.weight]
    with torch.no_grad():  # the zero-initialised temporal layers: give the previous frame a say
        for w in starts_at_zero:
            w.normal_(0.0, 2.0)
    extractions = []
    extract = model.extract_pv
    model.extract_pv = lambda images, view_mask=None: (
        extractions.append(images.shape[:2]) or extract(images, view_mask)
    )
    conds = expand_conditions(
        ["full", "missing", "persistent:CAM_FRONT", "persistent:CAM_BACK", "random:2", "persistent-random:1"]
        + ["corruption:brightness:easy", "corruption:camera_crash:hard"],
        rig.names,
    )
    loader = [_sequence_batch()]
    shared = run_benchmark(model, loader, conds, rig.names, grid, top_k=5, condition_batch=condition_batch)
    # the complete current frame, the blank view, the previous frame, one per corruption
    assert len(extractions) == 5
    direct = run_benchmark(_ImagesOnlyWithPrevious(model), loader, conds, rig.names, grid, top_k=5)
    for name in map(str, conds):
        for a, b in zip(shared.predictions[name], direct.predictions[name]):
            np.testing.assert_allclose(np.asarray(a["scores"]), np.asarray(b["scores"]), rtol=1e-5, atol=1e-7)
            np.testing.assert_allclose(np.asarray(a["pts"]), np.asarray(b["pts"]), atol=1e-4)
    # the previous frame is read: other previous images change the persistent failure's predictions
    other = run_benchmark(model, [_sequence_batch(prev_images_seed=3)], conds, rig.names, grid, top_k=5)
    a, b = other.predictions["persistent:CAM_BACK"][0], shared.predictions["persistent:CAM_BACK"][0]
    change = np.abs(np.asarray(a["scores"]) - np.asarray(b["scores"])).max()
    assert change > 1e-6  # ~1e-5 here, against ~6e-9 between the shared and the direct path


def test_a_single_frame_model_on_sequence_data_shares_its_features():
    from safemap_geo.geometry import CameraRig
    from safemap_geo.models import MapTRLite

    rig, grid = CameraRig.nuscenes((32, 96)).to(dtype=torch.float32), BevGrid(resolution=3.0)
    torch.manual_seed(0)
    model = MapTRLite(rig, grid, **TINY)
    extractions = []
    extract = model.extract_pv
    model.extract_pv = lambda images, view_mask=None: (
        extractions.append(images.shape[:2]) or extract(images, view_mask)
    )
    conds = expand_conditions(["full", "missing", "persistent:CAM_BACK"], rig.names)
    shared = run_benchmark(model, [_sequence_batch()], conds, rig.names, grid, top_k=5)
    assert len(extractions) == 2  # the complete current frame and the blank view; the previous frame unread
    direct = run_benchmark(
        _ImagesOnlyWithPrevious(model), [_sequence_batch()], conds, rig.names, grid, top_k=5
    )
    for name in map(str, conds):
        for a, b in zip(shared.predictions[name], direct.predictions[name]):
            np.testing.assert_allclose(np.asarray(a["scores"]), np.asarray(b["scores"]), atol=1e-5)


def test_ablate_previous_blanks_or_shuffles_the_previous_frames():
    from safemap_geo.lit.view_masking import ablate_previous

    batch = _sequence_batch()
    assert ablate_previous(batch, "keep") is batch
    blank = ablate_previous(batch, "blank")
    assert not blank["prev_images"].any() and not blank["prev_view_mask"].any()
    assert blank["images"] is batch["images"] and blank["prev_T_ego"] is batch["prev_T_ego"]
    shuffled = ablate_previous(batch, "shuffle")
    assert torch.equal(shuffled["prev_images"][0], batch["prev_images"][1])
    assert torch.equal(shuffled["prev_images"][1], batch["prev_images"][0])
    assert shuffled["prev_view_mask"].all() and shuffled["prev_T_ego"] is batch["prev_T_ego"]
    with pytest.raises(
        ValueError, match=r"eval.previous_frame must be one of \['keep', 'blank', 'shuffle'\]"
    ):
        ablate_previous(batch, "zero")
    with pytest.raises(ValueError, match="needs sequence data"):
        ablate_previous(_loader(2, 2)[0], "blank")
    one = {**batch, "prev_images": batch["prev_images"][:1]}
    with pytest.raises(ValueError, match="at least 2 samples"):
        ablate_previous(one, "shuffle")


def test_a_blanked_previous_frame_scores_as_a_sequence_without_any_previous_view():
    from safemap_geo.geometry import CameraRig
    from safemap_geo.models.safemap import SafeMap

    rig, grid = CameraRig.nuscenes((32, 96)).to(dtype=torch.float32), BevGrid(resolution=3.0)
    torch.manual_seed(0)
    gpvr = dict(num_points=4, num_heads=2, num_blocks=1, sampler="ray", temporal=True)
    model = SafeMap(rig, grid, gpvr=gpvr, **TINY)
    with torch.no_grad():
        model.gpvr.prev_attention.output_proj.weight.normal_(0.0, 2.0)
    conds = expand_conditions(["persistent:CAM_BACK", "full"], rig.names)
    batch = _sequence_batch()
    empty = {**batch, "prev_images": torch.zeros_like(batch["prev_images"])}
    empty["prev_view_mask"] = torch.zeros(2, 1, 6, dtype=torch.bool)
    blank = run_benchmark(model, [batch], conds, rig.names, grid, top_k=5, previous_frame="blank")
    direct = run_benchmark(model, [empty], conds, rig.names, grid, top_k=5)
    kept = run_benchmark(model, [batch], conds, rig.names, grid, top_k=5)
    a, b, c = (r.predictions["persistent:CAM_BACK"][0]["scores"] for r in (blank, direct, kept))
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-6)
    assert np.abs(np.asarray(a) - np.asarray(c)).max() > 1e-6  # the previous frame was read when kept
    with pytest.raises(ValueError, match="eval.previous_frame must be one of"):
        run_benchmark(model, [batch], conds, rig.names, grid, previous_frame="none")


def test_the_result_keeps_the_pose_of_the_previous_frame_the_model_reads():
    from safemap_geo.data.synthroad.sequence import pose_matrix
    from safemap_geo.geometry import CameraRig
    from safemap_geo.models import MapTRLite

    rig, grid = CameraRig.nuscenes((32, 96)).to(dtype=torch.float32), BevGrid(resolution=3.0)
    torch.manual_seed(0)
    batch = _sequence_batch()
    batch["prev_images"] = torch.cat([batch["prev_images"]] * 2, dim=1)  # t-1 and t-2
    poses = [np.linalg.inv(pose_matrix(-4.0 * t, 0.0, 0.0)) for t in (1, 2)]
    batch["prev_T_ego"] = torch.from_numpy(np.stack(poses)).float()[None].expand(2, 2, 4, 4).clone()
    conds = expand_conditions(["persistent:CAM_BACK"], rig.names)
    for frame in (1, 2):
        model = MapTRLite(rig, grid, temporal_fusion=True, temporal_frame=frame, **TINY)
        result = run_benchmark(model, [batch], conds, rig.names, grid, top_k=5)
        np.testing.assert_allclose(result.prev_T_ego[0], poses[frame - 1], atol=1e-6)
    result = run_benchmark(MapTRLite(rig, grid, **TINY), [batch], conds, rig.names, grid, top_k=5)
    np.testing.assert_allclose(result.prev_T_ego[1], poses[0], atol=1e-6)  # a single-frame model: t-1


def _sequence_loader(n=4, bs=2, frames=2):
    """Static scenes seen from a still ego: every frame shows the same line with the same instance id."""
    batches = []
    for start, b in zip(range(0, n, bs), _loader(n, bs)):
        k = len(b["gt_pts"])
        b["prev_images"] = torch.rand(k, frames, 6, 3, 4, 8) + 0.1
        b["prev_T_ego"] = torch.eye(4).repeat(k, frames, 1, 1)
        prev_gt = [{"pts": [LINE], "labels": np.array([2]), "ids": np.array([0])} for _ in range(frames)]
        b["meta"] = [{"index": start + i, "gt_ids": np.array([0]), "prev_gt": prev_gt} for i in range(k)]
        batches.append(b)
    return batches


def test_rows_name_their_metric_and_carry_iou_and_cmap():
    from safemap_geo.lit.scoring import Scoring

    conds = expand_conditions(["full", "missing:CAM_FRONT"], CAMS)
    scoring = Scoring(window_label="60x30", also=("iou", "cmap"))
    result = run_benchmark(_Oracle(), _sequence_loader(), conds, CAMS, GRID, top_k=3, scoring=scoring)
    by = {r["condition"]: r for r in result.rows}
    for r in result.rows:
        assert (r["metric"], r["thresholds"], r["range"]) == ("chamfer", "maptr", "60x30")
        assert r["metrics"]["iou"]["thresholds"] == "iou"
    assert by["full"]["metrics"]["iou"]["mAP"] == pytest.approx(1.0)
    cmap = by["full"]["metrics"]["cmap"]
    assert cmap["mAP"] == pytest.approx(1.0) and cmap["frames"] == 4 * 3
    assert "cmap" not in by["missing:CAM_FRONT"]["metrics"]
    # the default scoring gives the same mAP as before and names it
    plain = run_benchmark(_Oracle(), _loader(), conds, CAMS, GRID, top_k=3)
    assert [r["mAP"] for r in plain.rows] == [r["mAP"] for r in result.rows]
    assert all("metrics" not in r and r["thresholds"] == "maptr" for r in plain.rows)


def test_cmap_needs_sequence_ground_truth():
    from safemap_geo.lit.scoring import Scoring

    conds = expand_conditions(["full"], CAMS)
    with pytest.raises(ValueError, match="needs sequence data"):
        run_benchmark(_Oracle(), _loader(), conds, CAMS, GRID, scoring=Scoring(also=("cmap",)))
