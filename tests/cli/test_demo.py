import subprocess
import sys

from safemap_geo.cli import demo


def test_stages_train_then_evaluate_into_runs_demo():
    stages = demo.build_stages()
    assert [s.name for s in stages] == [
        "train baseline", "evaluate baseline", "train baseline+maskaug", "evaluate baseline+maskaug",
        "train safemap-image", "evaluate safemap-image", "G-PVR reference points",
    ]
    train, ev = stages[:2]
    assert not any(o.startswith("model.init_from=") for o in train.overrides)
    for fine_tune in (stages[2], stages[4]):
        assert "model.init_from=runs/demo/baseline/checkpoints/last.ckpt" in fine_tune.overrides
    assert train.module == "safemap_geo.cli.train" and "experiment=demo" in train.overrides
    assert "hydra.run.dir=runs/demo/baseline" in train.overrides and "ckpt_path=last" in train.overrides
    assert ev.module == "safemap_geo.cli.evaluate"
    assert "ckpt_path=runs/demo/baseline/checkpoints/last.ckpt" in ev.overrides and "split=test" in ev.overrides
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
    assert demo.main(["--out", str(tmp_path), "--override", "data.train_size=8"]) == 0
    assert [c[2] for c in calls] == ["safemap_geo.cli.train", "safemap_geo.cli.evaluate"] * 3 + [
        "safemap_geo.cli.gpvr_figure"]
    assert calls[0][0] == sys.executable and "data.train_size=8" in calls[0]
    assert "| condition | baseline |" in capsys.readouterr().out


def test_main_stops_at_a_failing_stage(tmp_path, monkeypatch):
    calls = []
    monkeypatch.setattr(subprocess, "call", lambda cmd: calls.append(cmd) or 3)
    assert demo.main(["--out", str(tmp_path)]) == 3
    assert len(calls) == 1


def test_list_prints_commands(capsys):
    assert demo.main(["--list"]) == 0
    out = capsys.readouterr().out
    assert "safemap_geo.cli.train experiment=demo" in out and "safemap_geo.cli.evaluate" in out
