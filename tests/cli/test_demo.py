import subprocess
import sys

import pytest

from safemap_geo.cli import demo as demo_cli
from safemap_geo.study import demo


def test_stages_train_then_evaluate_into_runs_demo():
    stages = demo.build_stages()
    assert [s.name for s in stages] == [
        "train baseline",
        "evaluate baseline",
        "train baseline+maskaug",
        "evaluate baseline+maskaug",
        "train safemap-image",
        "evaluate safemap-image",
        "G-PVR reference points",
    ]
    train, ev = stages[:2]
    assert not any(o.startswith("model.init_from=") for o in train.overrides)
    for fine_tune in (stages[2], stages[4]):
        assert "model.init_from=runs/demo/baseline/checkpoints/last.ckpt" in fine_tune.overrides
    assert train.module == "safemap_geo.cli.train" and "experiment=demo" in train.overrides
    assert "hydra.run.dir=runs/demo/baseline" in train.overrides and "ckpt_path=last" in train.overrides
    assert ev.module == "safemap_geo.cli.evaluate"
    assert (
        "ckpt_path=runs/demo/baseline/checkpoints/last.ckpt" in ev.overrides and "split=test" in ev.overrides
    )
    assert "hydra.run.dir=runs/demo" in ev.overrides
    assert train.command(["trainer.max_steps=3"])[-1] == "trainer.max_steps=3"
    assert "trainer.max_steps=3" not in ev.command(["trainer.max_steps=3"])


def test_main_runs_stages_in_order_and_prints_the_table(tmp_path, monkeypatch, capsys):
    calls = []

    def fake_call(cmd):
        calls.append(cmd)
        if cmd[2] == "safemap_geo.cli.evaluate":
            (tmp_path / "report.md").write_text("| condition | baseline |\n")
        return 0

    monkeypatch.setattr(subprocess, "call", fake_call)
    assert demo_cli.main(["--out", str(tmp_path), "--override", "data.train_size=8"]) == 0
    assert [c[2] for c in calls] == ["safemap_geo.cli.train", "safemap_geo.cli.evaluate"] * 3 + [
        "safemap_geo.cli.gpvr_figure"
    ]
    assert calls[0][0] == sys.executable and "data.train_size=8" in calls[0]
    assert "| condition | baseline |" in capsys.readouterr().out


def test_main_stops_at_a_failing_stage(tmp_path, monkeypatch):
    calls = []
    monkeypatch.setattr(subprocess, "call", lambda cmd: calls.append(cmd) or 3)
    assert demo_cli.main(["--out", str(tmp_path)]) == 3
    assert len(calls) == 1


def test_list_prints_commands(capsys):
    assert demo_cli.main(["--list"]) == 0
    out = capsys.readouterr().out
    assert "safemap_geo.cli.train experiment=demo" in out and "safemap_geo.cli.evaluate" in out


def test_stages_carry_the_time_estimate_of_the_rest_of_the_demo():
    spec = demo.load_demo()
    stages = [s for s in demo.build_stages(spec) if s.module == "safemap_geo.cli.train"]
    later = [
        float(
            next(o for o in s.overrides if o.startswith("callbacks.step_estimate.later_steps=")).split("=")[1]
        )
        for s in stages
    ]
    assert later[0] > later[1] > later[2] > 0  # less of the demo is left after each stage
    steps = [demo.planned_steps(m["experiment"]) for m in spec["models"]]
    last = spec["models"][-1]
    assert later[-1] == pytest.approx(
        spec["eval_cost"] / last["step_cost"], abs=0.5
    )  # its own evaluation only
    first = spec["models"][0]
    expected = 3 * spec["eval_cost"] + sum(n * m["step_cost"] for m, n in zip(spec["models"][1:], steps[1:]))
    assert later[0] == pytest.approx(expected / first["step_cost"], abs=0.5)


def test_demo_plan_is_read_from_config_and_checked(tmp_path):
    spec = demo.load_demo()
    assert [m["name"] for m in spec["models"]] == ["baseline", "baseline+maskaug", "safemap-image"]
    plan = tmp_path / "plan.yaml"
    plan.write_text(
        "models:\n  - {name: a, experiment: demo}\n  - {name: b, experiment: demo_maskaug, init_from: a}\n"
    )
    stages = demo.build_stages(demo.load_demo(plan), out="o", steps=[10, 5])
    assert [s.name for s in stages][:4] == ["train a", "evaluate a", "train b", "evaluate b"]
    assert "model.init_from=o/a/checkpoints/last.ckpt" in stages[2].overrides
    for text, match in [
        ("models: []\n", "at least one"),
        ("models:\n  - {name: a}\n", "name and an experiment"),
        ("models:\n  - {name: a, experiment: demo, init_from: z}\n", "not an earlier model"),
        ("budget_min: 0\nmodels:\n  - {name: a, experiment: demo}\n", "budget_min"),
        ("modles: []\n", "keys among"),
    ]:
        plan.write_text(text)
        with pytest.raises(ValueError, match=match):
            demo.load_demo(plan)
    assert demo_cli.main(["--plan", str(tmp_path / "none.yaml"), "--list"]) == 2


def test_training_summary_marks_a_run_that_stopped_early(tmp_path, monkeypatch):
    for name in ("baseline", "baseline+maskaug"):
        (tmp_path / name / ".hydra").mkdir(parents=True)
        (tmp_path / name / ".hydra" / "config.yaml").write_text("trainer:\n  max_steps: 1000\n")
    steps = {"baseline": (1000, 1000), "baseline+maskaug": (305, 1000), "safemap-image": (None, None)}
    monkeypatch.setattr(demo, "trained_steps", lambda run_dir: steps[run_dir.name])
    text = demo.training_summary(tmp_path, ["baseline", "baseline+maskaug", "safemap-image"])
    assert "baseline: 1000 of 1000 steps\n" in text
    assert "baseline+maskaug: 305 of 1000 steps, CUT SHORT" in text
    assert "safemap-image: no checkpoint" in text


def test_trained_steps_reads_the_planned_steps(tmp_path):
    (tmp_path / ".hydra").mkdir()
    (tmp_path / ".hydra" / "config.yaml").write_text("trainer:\n  max_steps: 300\n")
    assert demo.trained_steps(tmp_path) == (None, 300)


@pytest.mark.parametrize("experiment", ["demo", "demo_maskaug", "demo_safemap"])
def test_demo_stages_run_fixed_steps_into_the_sample_cache(experiment):
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from safemap_geo.utils.paths import config_dir

    GlobalHydra.instance().clear()
    with initialize_config_dir(str(config_dir()), version_base="1.3"):
        cfg = compose("train", overrides=[f"experiment={experiment}"])
    assert cfg.trainer.get("max_time") is None  # no wall-clock limit decides what the demo computes
    assert cfg.trainer.max_steps == demo.planned_steps(experiment) > 0
    assert cfg.callbacks.step_estimate._target_ == "safemap_geo.lit.budget.StepTimeEstimate"
    assert cfg.data.cache_dir == cfg.paths.cache_dir
