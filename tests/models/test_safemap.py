"""Tests of safemap_geo.models.safemap (and the SafeMap model and ablation configs)."""

from __future__ import annotations

import itertools
import warnings
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.core.override_parser.overrides_parser import OverridesParser
from omegaconf import OmegaConf
from tiny_models import GPVR_TINY, TINY, images, view_mask

from safemap_geo.lit.builders import build_model
from safemap_geo.lit.checkpoint import load_baseline_weights
from safemap_geo.models.maptr import MapTRLite
from safemap_geo.models.safemap import SafeMap, pv_feature_size

CONF = Path(__file__).resolve().parents[2] / "conf"


def _baseline_from(model: SafeMap, tiny_model) -> MapTRLite:
    base = tiny_model("baseline")
    base.load_state_dict({k: v for k, v in model.state_dict().items() if not k.startswith("gpvr.")})
    return base


# ---------------------------------------------------------------------------------------------- forward
def test_full_views_is_exactly_the_baseline_path(tiny_model, monkeypatch):
    model = tiny_model("safemap").eval()
    base = _baseline_from(model, tiny_model).eval()
    monkeypatch.setattr(
        model.gpvr, "forward", lambda *a, **k: pytest.fail("G-PVR ran with every view present")
    )
    x = images()
    with torch.no_grad():
        for mask in (None, torch.ones(2, 6, dtype=torch.bool)):
            out, ref = model(x, mask), base(x, mask)
            assert torch.equal(out["pred_logits"], ref["pred_logits"])
            assert torch.equal(out["pred_points"], ref["pred_points"])
            assert torch.equal(out["bev"], ref["bev"])
            assert out["aux_losses"] == {}
    assert model.pv_size == (2, 6) == pv_feature_size((32, 96), 16)


def test_eval_with_missing_views_runs_gpvr(tiny_model):
    model = tiny_model("safemap").eval()
    calls = []
    model.gpvr.register_forward_hook(lambda mod, inp, out: calls.append(out.camera.tolist()))
    x = images()
    mask = view_mask(2, {0: [0], 1: [3, 5]})
    with torch.no_grad():
        out = model(x, mask)
    assert calls == [[0, 3, 5]]
    assert out["pred_logits"].shape == (2, 4, 3) and out["pred_points"].shape == (2, 4, 5, 2)
    assert len(out["aux_outputs"]) == 1 and out["aux_losses"] == {}
    with torch.no_grad():
        rec = model.reconstruct(model.extract_pv(x, mask), mask)
    assert rec.features.shape == (3, 16, 2, 6) and rec.camera.tolist() == [0, 3, 5]
    # G-PVR off: the baseline's masked path
    off = tiny_model("safemap", gpvr={"enabled": False}).eval()
    base = _baseline_from(off, tiny_model).eval()
    with torch.no_grad():
        assert torch.equal(off(x, mask)["pred_logits"], base(x, mask)["pred_logits"])


@pytest.mark.parametrize("norm", ["gn", "bn"])
def test_training_losses_and_the_student_never_sees_missing_views(tiny_model, norm):
    model = tiny_model("safemap", norm=norm).train()
    assert model._share_pv() == (norm == "gn")  # BatchNorm in training mode mixes views: two passes
    x = images(seed=1).requires_grad_(True)
    mask = view_mask(2, {0: [0], 1: [4]})
    out = model(x, mask)
    aux = out["aux_losses"]
    assert set(aux) == {"loss_rec", "loss_cor"}
    assert all(torch.isfinite(v) and v.requires_grad and float(v.detach()) > 0 for v in aux.values())
    total = out["pred_logits"].sum() + out["pred_points"].sum() + aux["loss_rec"] + aux["loss_cor"]
    total.backward()
    # nothing of the missing views reaches the loss through a gradient: the student does not see them and
    # the complete-view teacher is run without gradient
    assert x.grad[~mask].abs().sum() == 0
    assert x.grad[mask].abs().sum() > 0
    assert all(p.grad is not None for p in model.gpvr.parameters())
    # changing the missing views' content changes the teacher's targets, never the student's output
    x2 = x.detach().clone()
    x2[~mask] = torch.rand_like(x2[~mask])
    torch.manual_seed(0)
    a = model(x.detach(), mask)
    torch.manual_seed(0)
    b = model(x2, mask)
    assert torch.equal(a["pred_logits"], b["pred_logits"]) and torch.equal(a["bev"], b["bev"])
    assert not torch.equal(a["aux_losses"]["loss_cor"], b["aux_losses"]["loss_cor"])
    assert not torch.equal(a["aux_losses"]["loss_rec"], b["aux_losses"]["loss_rec"])


def test_teacher_runs_without_gradient(tiny_model):
    for shared in (True, False):
        model = tiny_model("safemap", norm="gn", shared_pv=shared).train()
        bev_calls: list[tuple[bool, bool]] = []

        def hook(mod, inp, out, calls=bev_calls):
            calls.append((inp[0].requires_grad, out.requires_grad))

        model.bev_encoder.register_forward_hook(hook)
        model(images(), view_mask(2, {0: [2]}))
        # student first (with gradient), then the teacher (inputs and output without)
        assert bev_calls == [(True, True), (False, False)]


def test_training_without_missing_views_has_zero_aux_losses(tiny_model):
    model = tiny_model("safemap").train()
    out = model(images(), None)
    assert float(out["aux_losses"]["loss_rec"]) == 0.0 and float(out["aux_losses"]["loss_cor"]) == 0.0


def test_module_flags_and_samplers(tiny_model):
    x, mask = images(), view_mask(2, {1: [1]})
    off = tiny_model("safemap", gpvr={"enabled": False}).train()
    aux = off(x, mask)["aux_losses"]
    assert off.gpvr is None and float(aux["loss_rec"]) == 0.0 and float(aux["loss_cor"].detach()) > 0
    with pytest.raises(ValueError, match="disabled"):
        off.reconstruct(torch.zeros(1, 6, 16, 2, 6), mask[:1])
    no_cor = tiny_model("safemap", dbevc={"enabled": False}).train()
    aux = no_cor(x, mask)["aux_losses"]
    assert float(aux["loss_cor"]) == 0.0 and float(aux["loss_rec"].detach()) > 0
    mean = tiny_model("safemap", gpvr={"sampler": "mean"}).train()
    aux = mean(x, mask)["aux_losses"]
    assert float(aux["loss_rec"]) == 0.0 and float(aux["loss_cor"].detach()) > 0
    kl = tiny_model("safemap", dbevc={"distance": "kl", "weight": 2.0}).train()
    assert float(kl(x, mask)["aux_losses"]["loss_cor"].detach()) > 0
    # weights scale the losses
    a = tiny_model("safemap", seed=3, norm="gn").train()
    b = tiny_model("safemap", seed=3, norm="gn", gpvr={"rec_weight": 0.1}, dbevc={"weight": 10.0}).train()
    la, lb = a(x, mask)["aux_losses"], b(x, mask)["aux_losses"]
    assert torch.allclose(lb["loss_rec"], 2 * la["loss_rec"]) and torch.allclose(
        lb["loss_cor"], 2 * la["loss_cor"]
    )


def test_teacher_images_and_black_teacher(tiny_model):
    model = tiny_model("safemap", norm="gn").train()
    x, mask = images(), view_mask(2, {0: [3]})
    dropped = x * mask[:, :, None, None, None]
    with pytest.warns(UserWarning, match="black"):
        aux = model(dropped, mask)["aux_losses"]
    assert float(aux["loss_rec"]) == 0.0 and float(aux["loss_cor"]) == 0.0
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        aux = model(dropped, mask, teacher_images=x)["aux_losses"]
    assert float(aux["loss_rec"].detach()) > 0 and float(aux["loss_cor"].detach()) > 0
    with pytest.raises(ValueError, match="teacher_images"):
        model(dropped, mask, teacher_images=x[:1])


def test_bad_inputs_and_options(tiny_model):
    model = tiny_model("safemap")
    with pytest.raises(ValueError, match="view_mask"):
        model(images(), torch.ones(2, 5, dtype=torch.bool))
    with pytest.raises(ValueError, match="all views missing"):
        model(images(), torch.zeros(2, 6, dtype=torch.bool))
    with pytest.raises(ValueError, match="unknown gpvr keys"):
        tiny_model("safemap", gpvr={"simga": 3})
    with pytest.raises(ValueError, match="unknown dbevc keys"):
        tiny_model("safemap", dbevc={"dist": "mse"})
    with pytest.raises(ValueError, match="shared_pv"):
        tiny_model("safemap", shared_pv="yes")


# ---------------------------------------------------------------------------------------------- checkpoints
def _config(init_from):
    """A run config whose model is the tiny SafeMap of these tests, fine-tuned from ``init_from``."""
    rig_cfg = {
        "_target_": "safemap_geo.lit.factories.camera_rig",
        "preset": "nuscenes",
        "image_size": [32, 96],
    }
    grid_cfg = {"_target_": "safemap_geo.lit.factories.bev_grid", "resolution": 3.0}
    model = {"_target_": "safemap_geo.models.safemap.SafeMap", "rig": rig_cfg, "grid": grid_cfg}
    return OmegaConf.create({"model": {**model, "gpvr": GPVR_TINY, "init_from": str(init_from), **TINY}})


def test_load_baseline_weights_from_a_lightning_checkpoint(tiny_model, tmp_path):
    base = tiny_model("baseline", seed=5)
    path = tmp_path / "base.ckpt"
    torch.save({"state_dict": {f"model.{k}": v for k, v in base.state_dict().items()}, "epoch": 1}, path)
    model = tiny_model("safemap", seed=9)
    gpvr_before = {k: v.clone() for k, v in model.gpvr.state_dict().items()}
    info = load_baseline_weights(model, path)
    assert all(k.startswith("gpvr.") for k in info["missing"])
    for k, v in base.state_dict().items():
        assert torch.equal(model.state_dict()[k], v), k
    for k, v in model.gpvr.state_dict().items():
        assert torch.equal(gpvr_before[k], v)
    # the same through the config key (model.init_from)
    via_cfg = build_model(_config(path))
    assert isinstance(via_cfg, SafeMap)
    assert torch.equal(via_cfg.backbone.stem[0][0].weight, base.backbone.stem[0][0].weight)
    # errors name the problem
    with pytest.raises(ValueError, match="no such checkpoint"):
        load_baseline_weights(model, tmp_path / "nope.ckpt")
    other = tiny_model("baseline", pv_channels=8)
    torch.save(
        {"state_dict": {f"model.{k}": v for k, v in other.state_dict().items()}}, tmp_path / "other.ckpt"
    )
    with pytest.raises(ValueError, match="shape mismatch"):
        load_baseline_weights(model, tmp_path / "other.ckpt")
    partial = {f"model.{k}": v for k, v in base.state_dict().items() if not k.startswith("decoder.")}
    torch.save({"state_dict": partial}, tmp_path / "partial.ckpt")
    with pytest.raises(ValueError, match="baseline keys missing"):
        load_baseline_weights(model, tmp_path / "partial.ckpt")
    (tmp_path / "junk.ckpt").write_text("not a checkpoint")
    with pytest.raises(ValueError, match="not a readable checkpoint"):
        load_baseline_weights(model, tmp_path / "junk.ckpt")
    # a pickled callable is refused before it runs (torch.load with weights_only=True)
    marker = tmp_path / "ran"
    torch.save({"state_dict": {}, "hook": _OpenOnLoad(marker)}, tmp_path / "evil.ckpt")
    with pytest.raises(ValueError, match=r"init_from=.*evil.ckpt: refused: .*pickled Python objects"):
        build_model(_config(tmp_path / "evil.ckpt"))
    assert not marker.exists()


class _OpenOnLoad:
    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


# ---------------------------------------------------------------------------------------------- configs
@pytest.fixture(scope="module")
def hydra_conf():
    """``compose(overrides)`` of conf/train.yaml (Hydra's own node included), one Hydra context for all."""
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        yield lambda overrides: compose("train", overrides=list(overrides), return_hydra_config=True)


def _sweep_jobs(params) -> list[list[str]]:
    parsed = OverridesParser.create().parse_overrides([f"{k}={v}" for k, v in params.items()])
    choices = [[f"{o.get_key_element()}={v}" for v in o.sweep_string_iterator()] for o in parsed]
    return [list(job) for job in itertools.product(*choices)]


def test_safemap_configs_instantiate(hydra_conf):
    for name, sampler in (("safemap", "image"), ("safemap_ray", "ray")):
        cfg = hydra_conf([f"model={name}", "data.image_size=[32,96]", "grid.resolution=3.0"])
        model = build_model(cfg)
        assert isinstance(model, SafeMap) and model.gpvr.sampler_name == sampler
        assert model.rec_weight == 0.05 and model.dbevc.weight == 5.0 and model.dbevc.distance == "mse"
        # the baseline's sizes are inherited from maptr_lite.yaml
        assert cfg.model.pv_channels == hydra_conf([])["model"]["pv_channels"]


EXPECTED = {
    "gpvr_sampler": ({"model.gpvr.sampler": ["mean", "uniform", "image", "ray"]}, 4),
    "sigma": ({"model.gpvr.sigma": [1, 3, 5]}, 3),
    "ray_sigma": ({"model.gpvr.sigma_deg": [10, 20, None]}, 3),
    "modules": ({"model.gpvr.enabled": [True, False], "model.dbevc.enabled": [True, False]}, 4),
    "dbevc_distance": ({"model.dbevc.distance": ["mse", "l1", "kl"]}, 3),
    "rec_weight": ({"model.gpvr.rec_weight": [0.05, 1.0, 5.0]}, 3),
}


@pytest.mark.slow
def test_every_ablation_composes_and_sweeps(hydra_conf):
    files = sorted(p.stem for p in (CONF / "ablation").glob("*.yaml"))
    assert files == sorted([*EXPECTED, "base"])  # base: what the sweeps share, not a sweep itself
    for name, (values, n_jobs) in EXPECTED.items():
        cfg = hydra_conf([f"ablation={name}", "data.image_size=[32,96]", "grid.resolution=3.0"])
        params = OmegaConf.to_container(cfg.hydra.sweeper.params)
        assert set(params) == set(values), name
        assert cfg.hydra.mode.name == "MULTIRUN"
        assert cfg.model._target_.endswith("SafeMap") and cfg.module.view_masking.prob > 0
        jobs = _sweep_jobs(params)
        assert len(jobs) == n_jobs, name
        seen = []
        for job in jobs:
            job_cfg = hydra_conf([f"ablation={name}", "data.image_size=[32,96]", "grid.resolution=3.0", *job])
            seen.append(tuple(OmegaConf.select(job_cfg, k) for k in values))
            model = build_model(OmegaConf.merge(job_cfg, {"model": TINY}))
            assert isinstance(model, SafeMap)
            assert model.gpvr_enabled == job_cfg.model.gpvr.enabled
            assert model.dbevc_enabled == job_cfg.model.dbevc.enabled
            assert job_cfg.model_name.startswith("safemap")
        assert sorted(seen, key=repr) == sorted(itertools.product(*values.values()), key=repr), name
    # the parallel launcher composes with an ablation
    cfg = hydra_conf(["ablation=modules", "hydra/launcher=joblib_cpu"])
    assert cfg.hydra.launcher.n_jobs == 2 and "joblib" in cfg.hydra.launcher._target_.lower()
