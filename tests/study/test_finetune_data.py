"""A fine-tune's training scenes are drawn apart from the test scenes every evaluation scores, and each
training seed draws its own (conf/data/synthroad.yaml ``seed: ${seed}``; data/synthroad/dataset.py)."""

from __future__ import annotations

from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.utils import instantiate

from safemap_geo.study.plan import load_study
from safemap_geo.utils.paths import config_dir


def _compose(name, overrides):
    GlobalHydra.instance().clear()
    with initialize_config_dir(str(config_dir()), version_base="1.3"):
        return compose(name, overrides=list(overrides))


def _scene_ids(data_cfg, split, size):
    """The scene seeds (what a SynthRoad scene is generated from) of the first ``size`` samples of a split."""
    dataset = instantiate(data_cfg, cache_dir=None).dataset(split)
    return [dataset.scene_seed(i) for i in range(min(size, dataset.size))]


def test_finetune_scenes_are_not_test_scenes_and_differ_between_seeds():
    study = load_study("decisive")
    evaluation = _compose("eval", ["ckpt_path=unused"])
    assert int(evaluation.data.seed) == 42 and study["split"] == "test"
    train = {}
    for seed in study["seeds"]:  # 0, 1, 2
        cfg = _compose(
            "train", ["experiment=robust_safemap_tuned", f"protocol={study['protocol']}", f"seed={seed}"]
        )
        assert int(cfg.data.seed) == seed  # the fine-tune's scenes follow its training seed
        train[seed] = _scene_ids(cfg.data, "train", int(cfg.data.train_size))
    scored = _compose("train", ["experiment=robust_safemap_tuned", "seed=0"]).data
    scored.seed, scored.test_size = int(evaluation.data.seed), int(study["eval_size"])
    test = set(_scene_ids(scored, "test", int(study["eval_size"])))
    assert len(test) == int(study["eval_size"])
    for seed, ids in train.items():
        assert len(ids) == len(set(ids)) > 1000
        assert not test & set(ids), f"seed {seed}: a training scene is a test scene"
    streams = list(train.values())
    for i, a in enumerate(streams):
        for b in streams[i + 1 :]:
            assert not set(a) & set(b)  # three different training streams, not one reshuffled
