"""The study runner: stages, dependencies, skipping, parallel jobs, failures."""

import subprocess

import pytest

from safemap_geo.cli import study
from safemap_geo.study import plan, runner, summary


def _names(stages):
    return [s.name for s in stages]


def test_default_study_covers_every_arm_and_seed():
    assert plan.DEFAULT_STUDY == "robust"
    stages = plan.build_config_study(plan.load_study("robust"), seeds=(0, 1))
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
    assert (
        "eval.conditions=[full,missing,random,corruption]" in ev.stage.overrides
    )  # first seed: corruptions too
    assert "eval.conditions=[full,missing,random]" in by_name["evaluate safemap-image s1"].stage.overrides
    # the reference is never skipped for having a last.ckpt (it may be cut short): it resumes to its steps
    assert "ckpt_path=last" in by_name["train baseline"].stage.overrides
    # seed-major: the whole first-seed comparison comes before the second seed
    assert names.index("train safemap-ray s0") < names.index("train baseline+maskaug s1")
    # the ablations run at their experiment's steps (screen_steps: null), without the wedge split
    assert not any(o.startswith("trainer.max_steps") for o in by_name["train gpvr-only s0"].stage.overrides)
    assert "eval.wedge_split=true" not in ev.stage.overrides
    # the reference's evaluation waits for no comparison: after every arm's first seed, before the others
    first = [i for i, n in enumerate(names) if n.endswith(" s0")]
    assert max(first) < names.index("evaluate baseline") < names.index("train safemap-ray s1")
    moved = plan.build_config_study(plan.load_study("robust"), reference="r/b", eval_size=7)
    moved = {s.name: s for s in moved}
    assert "model.init_from=r/b/checkpoints/last.ckpt" in moved["train safemap-image s0"].stage.overrides
    assert "data.test_size=7" in moved["evaluate baseline"].stage.overrides


@pytest.mark.parametrize("seeds", [(), (0, 0), (-1,)])
def test_bad_seeds_are_rejected(seeds):
    with pytest.raises(ValueError, match="seed"):
        plan.build_config_study(plan.load_study("robust"), seeds=seeds)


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
    monkeypatch.setattr(runner.time, "sleep", lambda s: None)
    (tmp_path / "a").write_text("")  # a's marker: a finished
    S, St = runner.StudyStage, runner.Stage
    stages = [
        S(St("a", "m", ("a",))),
        S(St("b", "m", ("b",)), after=("a",)),
        S(St("c", "m", ("c",)), after=("b",)),
    ]
    assert runner.run_stages(stages, jobs=2, markers=tmp_path) == 0
    assert [c[0][-1] for c in started] == ["b", "c"]  # a skipped, c after b
    started.clear()
    # every stage runs with its own thread count, whether it starts alone or beside another, whatever --jobs
    stages = [
        S(St("p", "m", ("p",)), threads=2),
        S(St("q", "m", ("q",)), threads=1),
        S(St("r", "m", ("r",)), after=("p", "q"), threads=1),
    ]
    for jobs in (1, 2, 3):
        monkeypatch.setenv("OMP_NUM_THREADS", "7")
        assert runner.run_stages(stages, jobs=jobs) == 0
        assert [(c[0][-1], c[1]["OMP_NUM_THREADS"], c[1]["MKL_NUM_THREADS"]) for c in started] == [
            ("p", "2", "2"),
            ("q", "1", "1"),
            ("r", "1", "1"),
        ]
        started.clear()
    assert runner.run_stages([S(St("u", "m", ("u",)))], jobs=2) == 0
    assert started[0][1]["OMP_NUM_THREADS"] == "7"  # no count of its own: the environment's
    started.clear()
    stages = [S(St("x", "m", ("fail",))), S(St("y", "m", ("y",)), after=("x",))]
    assert runner.run_stages(stages, jobs=1) == 3
    assert len(started) == 1  # y never starts after x failed
    with pytest.raises(ValueError, match="jobs"):
        runner.run_stages(stages, jobs=0)


def test_list_prints_commands(capsys):
    assert study.main(["--list", "--seeds", "3"]) == 0
    out = capsys.readouterr().out
    assert "safemap_geo.cli.train experiment=robust_safemap model_name=safemap-image seed=3" in out
    # the thread count is part of a stage
    assert "\nOMP_NUM_THREADS=2 " in out and "OMP_NUM_THREADS=1 " in out
    assert study.main(["--seeds", "1", "1"]) == 2


def test_markers_make_a_rerun_skip_finished_stages(tmp_path, monkeypatch):
    started = []
    monkeypatch.setattr(subprocess, "Popen", lambda cmd, env=None: started.append(cmd[-1]) or _FakeProc(0))
    monkeypatch.setattr(runner.time, "sleep", lambda s: None)
    S, St = runner.StudyStage, runner.Stage
    stages = [S(St("train x s0", "m", ("t",))), S(St("evaluate x s0", "m", ("e",)), after=("train x s0",))]
    assert runner.run_stages(stages, markers=tmp_path / ".done") == 0
    assert started == ["t", "e"] and sorted(p.name for p in (tmp_path / ".done").iterdir()) == [
        "evaluate_x_s0",
        "train_x_s0",
    ]
    (tmp_path / ".done" / "evaluate_x_s0").unlink()
    started.clear()
    assert runner.run_stages(stages, markers=tmp_path / ".done") == 0
    assert started == ["e"]


_SPIN = """
import sys, time
t = time.process_time()
while time.process_time() - t < float(sys.argv[1]):
    pass
raise SystemExit(int(sys.argv[2]))
"""
_WAIT_FOR_SIGTERM = """
import pathlib, signal, sys, time
def stop(signum, frame):
    pathlib.Path(sys.argv[1], "got-sigterm").write_text("")
    raise SystemExit(143)
signal.signal(signal.SIGTERM, stop)
pathlib.Path(sys.argv[1], "ready").write_text("")
time.sleep(60)
raise SystemExit(0)
"""


def _stage_modules(tmp_path, monkeypatch):
    (tmp_path / "spin.py").write_text(_SPIN)
    (tmp_path / "wait_for_sigterm.py").write_text(_WAIT_FOR_SIGTERM)
    monkeypatch.setenv("PYTHONPATH", str(tmp_path))


def test_the_ledger_records_every_stage_process_with_its_cpu_time(tmp_path, monkeypatch):
    import json

    from safemap_geo.study.ledger import COST_FILE, cost_summary

    _stage_modules(tmp_path, monkeypatch)
    S, St = runner.StudyStage, runner.Stage
    stages = [
        S(St("train a s0", "spin", ("0.3", "0")), threads=2),
        S(St("evaluate a s0", "spin", ("0.2", "0")), after=("train a s0",), threads=1),
        S(St("train b s0", "spin", ("0.1", "5")), threads=1),
    ]
    out = tmp_path / "out"
    assert runner.run_stages(stages, jobs=1, markers=out / ".done", ledger=out) == 5
    records = json.loads((out / COST_FILE).read_text())
    assert [(r["stage"], r["exit"], r["threads"]) for r in records] == [
        ("train a s0", 0, 2),
        ("evaluate a s0", 0, 1),
        ("train b s0", 5, 1),  # a failed process is spent too
    ]
    for r, spun in zip(records, (0.3, 0.2, 0.1)):
        assert spun <= r["cpu_s"] <= r["wall_s"] + 0.2  # its own CPU time, not the runner's or a sibling's
    table = cost_summary(out)
    row = next(x for x in table.splitlines() if x.startswith("| a |"))
    train_h, eval_h = (float(v) for v in row.split("|")[2:4])
    assert train_h == pytest.approx(2 * records[0]["wall_s"] / 3600, abs=0.006)  # wall time x threads
    assert table.splitlines()[-1].endswith("| 3 |")
    # a rerun appends: the ledger keeps what every attempt cost
    (out / ".done" / "evaluate_a_s0").unlink()
    assert runner.run_stages(stages[:2], jobs=1, markers=out / ".done", ledger=out) == 0
    assert [r["stage"] for r in json.loads((out / COST_FILE).read_text())][3:] == ["evaluate a s0"]
    (out / COST_FILE).write_text("[{")
    alone = [S(St("evaluate c s0", "spin", ("0.0", "0")))]
    assert runner.run_stages(alone, ledger=out) == 0  # a broken ledger is set aside, never blocks a run
    assert (out / (COST_FILE + ".unreadable")).read_text() == "[{"
    assert len(json.loads((out / COST_FILE).read_text())) == 1
    (tmp_path / "file").write_text("")
    assert runner.run_stages(alone, ledger=tmp_path / "file" / "out") == 0  # an unwritable ledger: a line
    (out / COST_FILE).write_text('[{"stage": "train a s0"}]')
    with pytest.raises(ValueError, match="not a cost ledger"):
        cost_summary(out)
    assert cost_summary(tmp_path / "nowhere") == ""


def test_sigterm_stops_the_running_stages_records_them_and_starts_nothing(tmp_path, monkeypatch):
    import json
    import os
    import signal
    import threading
    import time

    _stage_modules(tmp_path, monkeypatch)
    S, St = runner.StudyStage, runner.Stage
    stages = [
        S(St("train a s0", "wait_for_sigterm", (str(tmp_path),)), threads=1),
        S(St("evaluate a s0", "spin", ("0.0", "0")), after=("train a s0",)),
    ]

    def stop_when_ready():
        deadline = time.monotonic() + 60
        while not (tmp_path / "ready").exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        os.kill(os.getpid(), signal.SIGTERM)  # the runner only: it passes the signal on

    before = signal.getsignal(signal.SIGTERM)
    threading.Thread(target=stop_when_ready, daemon=True).start()
    out = tmp_path / "out"
    assert runner.run_stages(stages, jobs=2, markers=out / ".done", ledger=out) == 143
    assert (tmp_path / "got-sigterm").exists()
    records = json.loads((out / "cost.json").read_text())
    assert [(r["stage"], r["exit"]) for r in records] == [("train a s0", 143)]  # evaluate never started
    assert not (out / ".done").exists()  # a stopped stage is not done: the same command resumes it
    assert signal.getsignal(signal.SIGTERM) is before


def test_status_and_summary_say_what_the_study_has_cost(tmp_path, capsys):
    from safemap_geo.eval.report import write_json_atomic
    from safemap_geo.study.ledger import record_cost

    out = tmp_path / "out"
    record_cost(out, "train baseline", 0.0, 3600.0, 7000.0, 2, 0)
    record_cost(out, "train x s0", 0.0, 1800.0, 1700.0, 1, 143)
    record_cost(out, "train x s0", 0.0, 1800.0, 1750.0, 1, 0)
    record_cost(out, "evaluate x s1", 0.0, 360.0, 350.0, None, 0)
    stages = plan.build_config_study(plan.load_study("decisive"), str(out), seeds=[0])
    text = summary.study_status(stages, str(out))
    assert "| baseline | 2.00 | 0.00 | 1.94 | 1 |" in text
    assert "| x | 1.00 | 0.10 | 1.06 | 3 |" in text  # both parts of the resumed training; eval: its CPU time
    assert "| **total** | 3.00 | 0.10 | 3.00 | 4 |" in text
    write_json_atomic(out / "report.json", {"results": [], "summary": {}})
    assert study.main(["--study", "decisive", "--out", str(out), "--summary"]) == 0
    assert "| **total** | 3.00 | 0.10 | 3.00 | 4 |" in (out / "comparisons.md").read_text()
    (out / "cost.json").write_text('[{"stage": "train x s0"}]')
    assert study.main(["--study", "decisive", "--out", str(out), "--status"]) == 2  # one line, no traceback
    assert capsys.readouterr().err.startswith(f"error: study: {out / 'cost.json'} is not a cost ledger")


# ------------------------------------------------------------ config-defined studies (conf/study/*.yaml)
def test_decisive_study_reads_its_arms_from_config():
    spec = plan.load_study("decisive")
    stages = plan.build_config_study(spec)
    by_name = {s.name: s for s in stages}
    seeds = spec["seeds"]
    deciding = [a["name"] for a in spec["arms"] if a.get("decides")]
    screened = [a["name"] for a in spec["arms"] if not a.get("decides")]
    for arm in deciding:
        assert all(f"train {arm} s{x}" in by_name and f"evaluate {arm} s{x}" in by_name for x in seeds)
    for arm in screened:
        assert f"train {arm} s{seeds[0]}" in by_name and f"train {arm} s{seeds[1]}" not in by_name
        assert (
            f"trainer.max_steps={spec['screen_steps']}" in by_name[f"train {arm} s{seeds[0]}"].stage.overrides
        )
    # the first seed of every arm, deciding arms first, then the further seeds
    names = [s.name for s in stages if s.name.startswith("train ") and s.name != "train baseline"]
    first = [f"train {a} s{seeds[0]}" for a in deciding + screened]
    assert names[: len(first)] == first
    assert names[len(first) :] == [f"train {a} s{x}" for x in seeds[1:] for a in deciding]
    naive = by_name["train naive-maskaug s0"].stage.overrides
    assert "model.masking_style=naive" in naive and "experiment=robust_maskaug" in naive
    assert f"protocol={spec['protocol']}" in naive
    assert f"model.init_from={spec['reference']['run']}/checkpoints/last.ckpt" in naive
    temporal = by_name["train temporal-ray-gpvr s1"].stage.overrides
    assert spec["sequence"] in temporal and "model.gpvr.temporal=true" in temporal
    ev = by_name["evaluate temporal-ray-gpvr s0"].stage.overrides
    assert "split=test" in ev and "eval.wedge_split=true" in ev
    assert 'eval.conditions=[full,missing,persistent,random,"persistent-random:1",corruption]' in ev
    assert "ckpt_path=runs/decisive/temporal-ray-gpvr-s0/checkpoints/last.ckpt" in ev
    assert "corruption" not in " ".join(by_name["evaluate temporal-ray-gpvr s1"].stage.overrides)
    assert "persistent" not in " ".join(by_name["evaluate safemap-image s0"].stage.overrides)  # single frames
    # fixed thread counts: the reference's training two, every other stage one, on any machine
    assert (spec["reference_threads"], spec["threads"]) == (2, 1)
    assert by_name["train baseline"].threads == 2
    assert {s.threads for s in stages if s.name != "train baseline"} == {1}
    plain = plan.build_config_study({k: v for k, v in spec.items() if "threads" not in k})
    assert {s.threads for s in plain} == {1}  # the default: one thread, the reference too


def test_config_study_split_is_one_override_and_smoke_is_tiny(tmp_path):
    spec = {**plan.load_study("decisive"), "split": "val"}
    stages = plan.build_config_study(
        spec, out=str(tmp_path), seeds=[0], smoke=True, arms=["temporal-ray-gpvr"]
    )
    assert [s.name for s in stages] == [
        "train baseline",
        "train temporal-ray-gpvr s0",
        "evaluate temporal-ray-gpvr s0",
        "evaluate baseline",
    ]
    train = stages[1].stage.overrides
    assert (
        "trainer.max_steps=2" in train
        and f"model.init_from={tmp_path}/reference/checkpoints/last.ckpt" in train
    )
    assert "split=val" in stages[2].stage.overrides and "data.val_size=200" in stages[2].stage.overrides
    assert "corruption" not in " ".join(stages[3].stage.overrides)
    with pytest.raises(ValueError, match="unknown arms"):
        plan.build_config_study(spec, arms=["nope"])


def test_load_study_rejects_bad_files(tmp_path):
    with pytest.raises(ValueError, match="known studies"):
        plan.load_study("no-such-study")
    bad = tmp_path / "bad.yaml"
    bad.write_text("arms: [{name: a}]\n")
    with pytest.raises(ValueError, match="name and an experiment"):
        plan.load_study(str(bad))
    bad.write_text("arms: [{name: a, experiment: e}, {name: a, experiment: f}]\n")
    with pytest.raises(ValueError, match="duplicate arm"):
        plan.load_study(str(bad))
    bad.write_text("arm: []\n")
    with pytest.raises(ValueError, match="unknown keys"):
        plan.load_study(str(bad))
    for value in ("0", "1.5", "true", "two"):
        bad.write_text(f"threads: {value}\narms: [{{name: a, experiment: e}}]\n")
        with pytest.raises(ValueError, match="threads must be an integer >= 1"):
            plan.load_study(str(bad))


@pytest.mark.parametrize(
    "entry, match",
    [
        ("{a: x}", "needs a and b"),
        ("{a: x, b: y, colour: red}", "needs a and b"),
        ("{a: x, b: nobody}", "unknown arms"),
        ("{a: x, b: y, target: lots}", "number of mAP points"),
        ("{a: x@mean, b: y}", "unknown arms"),  # x is not scored with swaps
    ],
)
def test_load_study_rejects_bad_comparisons(tmp_path, entry, match):
    bad = tmp_path / "bad.yaml"
    bad.write_text(f"arms: [{{name: x, experiment: e}}, {{name: y, experiment: e}}]\ncompare: [{entry}]\n")
    with pytest.raises(ValueError, match=match):
        plan.load_study(str(bad))


def test_swapped_scores_are_evaluations_of_the_arms_checkpoints(tmp_path):
    spec = plan.load_study("decisive")
    stages = {s.name: s for s in plan.build_config_study(spec)}
    arm = next(a for a in spec["arms"] if a.get("swaps"))
    for seed in spec["seeds"]:
        for mode in arm["swaps"]:
            stage = stages[f"evaluate {arm['name']}@{mode} s{seed}"]
            assert stage.after == (f"train {arm['name']} s{seed}",)
            overrides = stage.stage.overrides
            assert f"eval.gpvr_swap={mode}" in overrides and "eval.conditions=[missing]" in overrides
            assert f"model_name={arm['name']}@{mode}" in overrides
            assert f"ckpt_path=runs/decisive/{arm['name']}-s{seed}/checkpoints/last.ckpt" in overrides
    assert not any("gpvr_swap" in " ".join(s.stage.overrides) for n, s in stages.items() if "@" not in n)
    bad = tmp_path / "bad.yaml"
    bad.write_text("arms: [{name: a, experiment: e, swaps: [median]}]\n")
    with pytest.raises(ValueError, match="unknown swaps"):
        plan.load_study(str(bad))


def test_also_adds_the_metrics_of_each_kind_of_arm(tmp_path):
    spec = plan.load_study("decisive")
    stages = {s.name: s for s in plan.build_config_study(spec)}
    for arm in spec["arms"]:
        overrides = stages[f"evaluate {arm['name']} s0"].stage.overrides
        assert ("eval.also=[cmap]" in overrides) == bool(arm.get("sequence")), arm["name"]
    assert "eval.also=[cmap]" not in stages["evaluate baseline"].stage.overrides
    bad_kind = ("{frames: [cmap]}", "kinds single and sequence")
    for body, match in (bad_kind, ("{single: [fid]}", "unknown metrics")):
        bad = tmp_path / "bad.yaml"
        bad.write_text(f"also: {body}\narms: [{{name: a, experiment: e}}]\n")
        with pytest.raises(ValueError, match=match):
            plan.build_config_study(plan.load_study(str(bad)))


def test_decisive_comparisons_name_its_arms():
    spec = plan.load_study("decisive")
    pairs = {(c["a"], c["b"]) for c in spec["compare"]}
    assert {("safemap-image", "naive-maskaug"), ("safemap-image", "informed-maskaug")} <= pairs
    assert ("temporal-ray-gpvr", "informed-maskaug+bevfusion") in pairs
    # a screened arm (fewer steps) is compared only with another arm at the same steps
    screened = {a["name"] for a in spec["arms"] if not a.get("decides")}
    for a, b in pairs:  # (an arm scored with a feature swap, <arm>@<mode>, has its arm's steps)
        assert (a.split("@")[0] in screened) == (b.split("@")[0] in screened), (a, b)
    assert screened <= {x for p in pairs for x in p}  # and every screen is read against something


def test_summary_pairs_finished_seeds_and_writes_comparisons(tmp_path, capsys):
    from safemap_geo.eval.report import write_json_atomic

    rows = []
    for model, base in (("safemap-image", 0.40), ("informed-maskaug", 0.38)):
        for seed in (0, 1):
            for cam in ("CAM_FRONT", "CAM_BACK"):
                rows.append(
                    {"model": model, "condition": f"missing:{cam}", "mAP": base + 0.01 * seed, "seed": seed}
                )
    rows.append(
        {"model": "safemap-image", "condition": "missing:CAM_FRONT", "mAP": 0.9, "seed": 2}
    )  # unfinished
    cmap = {"mAP": 0.25, "mAP_same_predictions": 0.27}
    rows.append({"model": "temporal-ray-gpvr", "condition": "full", "mAP": 0.3, "seed": 0})
    rows[-1]["metrics"] = {"cmap": cmap}
    write_json_atomic(tmp_path / "report.json", {"results": rows, "summary": {}})
    write_json_atomic(
        tmp_path / "wedge_safemap-image-s0.json",
        {
            "model": "safemap-image",
            "seed": 0,
            "rows": [
                {"condition": "missing:CAM_FRONT", "group": "outside", "mAP": 0.5, "AP": {}, "num_gt": 3}
            ],
        },
    )
    args = ["--study", "decisive", "--out", str(tmp_path), "--summary"]
    assert study.main(args) == 0
    text = (tmp_path / "comparisons.md").read_text()
    assert text.strip() in capsys.readouterr().out  # printed as written
    line = next(x for x in text.splitlines() if x.startswith("| safemap-image − informed-maskaug"))
    assert "+2.0 ± 0.0" in line and line.endswith("| 2 |")  # seeds 0 and 1 only
    assert "| safemap-image | 50.0 (n 3) | 1 |" in text  # the wedge table
    assert "| temporal-ray-gpvr | 25.0 | 27.0 | 1 |" in text  # the C-mAP table
    (tmp_path / "wedge_broken.json").write_text("{")
    assert study.main(args) == 2
    assert "wedge_broken.json is not valid JSON" in capsys.readouterr().err
    assert study.main(["--study", "decisive", "--out", str(tmp_path / "empty"), "--summary"]) == 2
    assert "no evaluation has finished" in capsys.readouterr().err


def test_summary_adds_the_scene_bootstrap_when_the_arms_saved_match_records(tmp_path):
    import numpy as np
    from vector_scenes import random_scene

    from safemap_geo.eval.bootstrap import write_match_file
    from safemap_geo.eval.chamfer_ap import evaluate
    from safemap_geo.eval.paired import paired_difference
    from safemap_geo.eval.report import write_json_atomic
    from safemap_geo.study.summary import scene_interval, summarize_study

    preds, gts = random_scene(5, num_samples=20)
    rng = np.random.default_rng(0)
    rows = []
    for model in ("safemap-image", "informed-maskaug"):
        for seed in (0, 1):
            records = {}
            for cam in ("CAM_FRONT", "CAM_BACK"):
                noisy = [{**p, "scores": list(rng.permutation(p["scores"]))} for p in preds]
                out = evaluate(preds if model == "safemap-image" else noisy, gts, return_matches=True)
                records[f"missing:{cam}"] = out["matches"]
                rows.append({"model": model, "condition": f"missing:{cam}", "mAP": out["mAP"], "seed": seed})
            if (model, seed) != ("informed-maskaug", 1):
                write_match_file(tmp_path / f"matches_{model}-s{seed}.npz", records, list(range(20)))
    write_json_atomic(tmp_path / "report.json", {"results": rows, "summary": {}})
    spec = plan.load_study("decisive")
    text = summarize_study(spec, str(tmp_path))
    line = next(x for x in text.splitlines() if x.startswith("| safemap-image − informed-maskaug"))
    assert "scenes, 95 %" not in text and line.endswith("| 2 |")  # seed 1 of one arm has no record yet
    write_match_file(tmp_path / "matches_informed-maskaug-s1.npz", records, list(range(20)))
    comparison = paired_difference(rows, "safemap-image", "informed-maskaug")
    scene = scene_interval(str(tmp_path), comparison, replicates=100)
    assert scene["diff"] == pytest.approx(comparison["mean"], abs=1e-9)  # the statistic of the report's rows
    assert scene["lo"] <= comparison["mean"] <= scene["hi"] and scene["num_scenes"] == 20
    text = summarize_study(spec, str(tmp_path))
    line = next(x for x in text.splitlines() if x.startswith("| safemap-image − informed-maskaug"))
    assert line.split("|")[6].strip().startswith("[")
    # records that do not reproduce report.json's rows, or of other scenes, are refused by name
    shuffled = [{**p, "scores": list(rng.permutation(p["scores"]))} for p in preds]  # another model's output
    stale = {c: evaluate(shuffled, gts, return_matches=True)["matches"] for c in records}
    write_match_file(tmp_path / "matches_informed-maskaug-s1.npz", stale, list(range(20)))
    with pytest.raises(ValueError, match="stale"):
        summarize_study(spec, str(tmp_path))
    write_match_file(tmp_path / "matches_informed-maskaug-s1.npz", records, list(range(1, 21)))
    with pytest.raises(ValueError, match="matches_informed-maskaug-s1.npz was scored on other scenes"):
        summarize_study(spec, str(tmp_path))


def test_study_list_of_a_config_study(capsys):
    assert study.main(["--study", "decisive", "--list", "--seeds", "5"]) == 0
    out = capsys.readouterr().out
    assert (
        "model_name=temporal-ray-gpvr seed=5" in out
        and "hydra.run.dir=runs/decisive/temporal-ray-gpvr-s5" in out
    )
    assert study.main(["--study", "no-such-study", "--list"]) == 2
    assert study.main(["--list", "--test-size", "0"]) == 2


@pytest.mark.slow
def test_smoke_runs_the_whole_chain(tmp_path, run_cli):
    """The decisive study's chain at toy size: reference, a temporal sequence arm, test-split evaluations."""
    out = tmp_path / "smoke"
    run_cli(
        "safemap_geo.cli.study",
        "--study",
        "decisive",
        "--smoke",
        "--out",
        str(out),
        "--seeds",
        "0",
        "--arms",
        "temporal-ray-gpvr",
        timeout=1200,
    )
    import json

    report = json.loads((out / "report.json").read_text())
    rows = {(r["model"], r["condition"]) for r in report["results"]}
    assert ("temporal-ray-gpvr", "persistent:CAM_FRONT") in rows and ("baseline", "missing:CAM_BACK") in rows
    assert {r["split"] for r in report["results"]} == {"test"}
    # the sequence arm's full-view row carries C-mAP (`also: {sequence: [cmap]}`), the single-frame ones none
    full = {r["model"]: r for r in report["results"] if r["condition"] == "full"}
    assert 0.0 <= full["temporal-ray-gpvr"]["metrics"]["cmap"]["mAP"] <= 1.0
    assert "cmap" not in full["baseline"].get("metrics", {})
    wedge = json.loads((out / "wedge_temporal-ray-gpvr-s0.json").read_text())
    assert {r["group"] for r in wedge["rows"]} == {"mostly-covered", "mostly-unseen", "outside"}
    from safemap_geo.eval.bootstrap import read_match_file

    matches = read_match_file(out / "matches_temporal-ray-gpvr-s0.npz")  # the summary's scene bootstrap
    assert {c for m, c in rows if m == "temporal-ray-gpvr"} == set(matches["records"])
    import hashlib

    # every row names its draw: the digest of the init_from it was fine-tuned from, and its run folder
    init_from = f"{out}/reference/checkpoints/last.ckpt"
    arm = [r for r in report["results"] if r["model"] == "temporal-ray-gpvr"]
    assert {r["reference"] for r in arm} == {hashlib.sha256(init_from.encode()).hexdigest()[:12]}
    assert {r["train_run"] for r in arm} == {"temporal-ray-gpvr-s0"}
    assert matches["meta"]["reference"] == arm[0]["reference"]
    assert all("reference" not in r for r in report["results"] if r["model"] == "baseline")
    from safemap_geo.eval.scene_csv import read_scene_folder
    from safemap_geo.study.rebuild import export_study, scene_rows

    export_study(out, tmp_path / "scenes")  # checks each record against report.json to 1e-9
    again = {
        (r["model"], r["condition"]): r["mAP"] for r in scene_rows(read_scene_folder(tmp_path / "scenes"))
    }
    assert again == pytest.approx(
        {(r["model"], r["condition"]): r["mAP"] for r in report["results"]}, abs=1e-9
    )
    export_study(out, tmp_path / "scenes", ["baseline"])  # a subset rewrites its runs and keeps the others
    assert {r["model"] for r in scene_rows(read_scene_folder(tmp_path / "scenes"))} == {
        "baseline",
        "temporal-ray-gpvr",
    }
    assert sorted(p.name for p in (out / ".done").iterdir()) == [
        "evaluate_baseline",
        "evaluate_temporal-ray-gpvr_s0",
        "train_baseline",
        "train_temporal-ray-gpvr_s0",
    ]
    cost = json.loads((out / "cost.json").read_text())  # what every stage process spent
    assert sorted(r["stage"] for r in cost) == sorted(
        p.name.replace("_", " ") for p in (out / ".done").iterdir()
    )
    assert all(r["exit"] == 0 and r["cpu_s"] > 0 for r in cost)


def test_status_shows_done_in_progress_and_pending(tmp_path, capsys):
    import torch

    out = tmp_path / "study"
    stages = plan.build_config_study(
        plan.load_study("decisive"), str(out), seeds=[0], reference=str(tmp_path / "ref")
    )
    (tmp_path / "ref" / "checkpoints").mkdir(parents=True)
    torch.save({"state_dict": {}, "global_step": 250}, tmp_path / "ref" / "checkpoints" / "last.ckpt")
    (out / ".done").mkdir(parents=True)
    (out / ".done" / "train_naive-maskaug_s0").write_text("")
    text = summary.study_status(stages, str(out))
    lines = dict(reversed(line.strip().split("  ", 1)) for line in text.splitlines()[:-1])
    assert lines["train baseline"] == "at step 250"  # a cut-short reference is in progress, not done
    assert lines["train naive-maskaug s0"] == "done"
    assert lines["evaluate naive-maskaug s0"] == "pending"
    assert text.splitlines()[-1].startswith(f"1 of {len(stages)} stages done")
    (tmp_path / "ref" / "checkpoints" / "last.ckpt").write_bytes(b"not a checkpoint")
    assert "unreadable last.ckpt" in summary.study_status(stages, str(out))
    assert study.main(["--study", "decisive", "--out", str(out), "--seeds", "0", "--status"]) == 0
    assert "train naive-maskaug s0" in capsys.readouterr().out
