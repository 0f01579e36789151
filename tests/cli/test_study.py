"""The issue-6 study runner: stages, dependencies, skipping, parallel jobs, failures."""

import subprocess

import pytest

from safemap_geo.cli import study


def _names(stages):
    return [s.name for s in stages]


def test_study_stages_cover_every_arm_and_seed():
    stages = study.build_study(seeds=(0, 1))
    names = _names(stages)
    for arm in ("baseline+maskaug", "safemap-image", "safemap-ray"):
        for seed in (0, 1):
            assert f"train {arm} s{seed}" in names and f"evaluate {arm} s{seed}" in names
    assert "train gpvr-only s0" in names and "train gpvr-only s1" not in names
    by_name = {s.name: s for s in stages}
    ray = by_name["train safemap-ray s1"].stage.overrides
    assert "model.gpvr.sampler=ray" in ray and "seed=1" in ray and "experiment=robust_safemap" in ray
    assert "model.init_from=runs/reference/baseline/checkpoints/last.ckpt" in ray
    assert by_name["train safemap-ray s1"].after == ("train baseline",)
    ev = by_name["evaluate safemap-image s0"]
    assert ev.after == ("train safemap-image s0",)
    assert "ckpt_path=runs/robust/safemap-image-s0/checkpoints/last.ckpt" in ev.stage.overrides
    assert "eval.conditions=[full,missing,random,corruption]" in ev.stage.overrides  # first seed: corruptions too
    assert "eval.conditions=[full,missing,random]" in by_name["evaluate safemap-image s1"].stage.overrides
    assert by_name["train baseline"].skip_if == "runs/reference/baseline/checkpoints/last.ckpt"
    # seed-major: the whole first-seed comparison comes before the second seed
    assert names.index("train safemap-ray s0") < names.index("train baseline+maskaug s1")


@pytest.mark.parametrize("seeds", [(), (0, 0), (-1,)])
def test_bad_seeds_are_rejected(seeds):
    with pytest.raises(ValueError, match="seed"):
        study.build_study(seeds=seeds)


class _FakeProc:
    def __init__(self, rc):
        self.rc = rc

    def poll(self):
        return self.rc


def test_run_stages_respects_dependencies_skips_and_failures(tmp_path, monkeypatch):
    started = []

    def fake_popen(cmd, env=None):
        started.append((cmd, env))
        return _FakeProc(3 if "fail" in cmd else 0)

    monkeypatch.setattr(subprocess, "Popen", fake_popen)
    monkeypatch.setattr(study.time, "sleep", lambda s: None)
    done_file = tmp_path / "last.ckpt"
    done_file.write_text("x")
    S, St = study.StudyStage, study.Stage
    stages = [
        S(St("a", "m", ("a",)), skip_if=str(done_file)),
        S(St("b", "m", ("b",)), after=("a",)),
        S(St("c", "m", ("c",)), after=("b",)),
    ]
    assert study.run_stages(stages, jobs=2) == 0
    assert [c[0][-1] for c in started] == ["b", "c"]  # a skipped, c after b
    assert started[0][1]["OMP_NUM_THREADS"] == str(max(1, (study.os.cpu_count() or 1) // 2))
    started.clear()
    stages = [S(St("x", "m", ("fail",))), S(St("y", "m", ("y",)), after=("x",))]
    assert study.run_stages(stages, jobs=1) == 3
    assert len(started) == 1  # y never starts after x failed
    with pytest.raises(ValueError, match="jobs"):
        study.run_stages(stages, jobs=0)


def test_list_prints_commands(capsys):
    assert study.main(["--list", "--seeds", "3"]) == 0
    out = capsys.readouterr().out
    assert "safemap_geo.cli.train experiment=robust_safemap model_name=safemap-image seed=3" in out
    assert study.main(["--seeds", "1", "1"]) == 2


def test_markers_make_a_rerun_skip_finished_stages(tmp_path, monkeypatch):
    started = []
    monkeypatch.setattr(subprocess, "Popen", lambda cmd, env=None: started.append(cmd[-1]) or _FakeProc(0))
    monkeypatch.setattr(study.time, "sleep", lambda s: None)
    S, St = study.StudyStage, study.Stage
    stages = [S(St("train x s0", "m", ("t",))), S(St("evaluate x s0", "m", ("e",)), after=("train x s0",))]
    assert study.run_stages(stages, markers=tmp_path / ".done") == 0
    assert started == ["t", "e"] and sorted(p.name for p in (tmp_path / ".done").iterdir()) == [
        "evaluate_x_s0", "train_x_s0"]
    (tmp_path / ".done" / "evaluate_x_s0").unlink()
    started.clear()
    assert study.run_stages(stages, markers=tmp_path / ".done") == 0
    assert started == ["e"]
