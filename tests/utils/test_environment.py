import json
import logging

import pytest
import torch

from safemap_geo.lit import training as train_cli
from safemap_geo.utils import environment as env

SETTING = {"torch": "2.13.0", "cpu_capability": "AVX2", "torch_threads": 1, "cuda_device": None, "cpu": "x"}


def test_environment_info_names_what_changes_the_floats():
    info = env.environment_info()
    assert set(env.COMPUTE_KEYS) <= set(info)
    assert info["torch"] == torch.__version__
    assert info["torch_threads"] == torch.get_num_threads()
    assert info["cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    assert info["logical_cpus"] >= 1 and info["cpu"]
    json.dumps(info)  # plain JSON


def test_record_start_appends_one_entry_per_start_and_reports_differences(tmp_path, monkeypatch):
    setting = dict(SETTING)
    monkeypatch.setattr(env, "environment_info", lambda: dict(setting))
    first, diff = env.record_start(tmp_path, 0)
    assert first["start_step"] == 0 and diff == []
    _, diff = env.record_start(tmp_path, 40)
    assert diff == []  # the same setting
    setting.update(cpu_capability="AVX512", torch_threads=2, cpu="y")  # the CPU's name alone is not a change
    _, diff = env.record_start(tmp_path, 80)
    assert diff == ["cpu_capability AVX2 -> AVX512", "torch_threads 1 -> 2"]
    starts = json.loads((tmp_path / env.ENVIRONMENT_FILE).read_text())
    assert [s["start_step"] for s in starts] == [0, 40, 80]
    assert [s["torch_threads"] for s in starts] == [1, 1, 2]
    assert not list(tmp_path.glob("*.tmp"))


@pytest.mark.parametrize("text", ["{", '{"a": 1}', "[1, 2]", "\udcff"])
def test_an_unreadable_record_is_set_aside_and_a_new_one_begins(tmp_path, text):
    path = tmp_path / env.ENVIRONMENT_FILE
    path.write_text(text, encoding="utf-8", errors="surrogateescape")
    entry, diff = env.record_start(tmp_path, 7)
    assert diff == []
    assert json.loads(path.read_text()) == [entry]
    assert (tmp_path / "environment.json.unreadable").read_bytes() == text.encode("utf-8", "surrogateescape")


def test_training_warns_when_a_resume_computes_on_another_setting(tmp_path, monkeypatch, caplog):
    setting = dict(SETTING)
    monkeypatch.setattr(env, "environment_info", lambda: dict(setting))
    caplog.set_level(logging.INFO, logger="safemap_geo.lit.training")
    train_cli._record_environment(str(tmp_path), 0)
    train_cli._record_environment(str(tmp_path), 5)
    assert not [r for r in caplog.records if r.levelno >= logging.WARNING]
    setting["torch_threads"] = 2
    train_cli._record_environment(str(tmp_path), 9)
    warnings = [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING]
    assert len(warnings) == 1
    assert "resumed at step 9" in warnings[0] and "torch_threads 1 -> 2" in warnings[0]


def test_evaluations_record_their_machine_beside_the_trainings_without_hiding_them(tmp_path, monkeypatch):
    setting = dict(SETTING)
    monkeypatch.setattr(env, "environment_info", lambda: dict(setting))
    env.record_start(tmp_path, 0)
    setting.update(torch_threads=2)
    scored = env.record_evaluation(tmp_path, {"evaluation": "safemap", "seed": 1, "step": 40})
    assert scored["evaluation"] == "safemap" and scored["torch_threads"] == 2 and "time" in scored
    setting.update(torch_threads=1)
    _, diff = env.record_start(tmp_path, 40)
    assert diff == []  # a resume is compared with the previous training start, not with the evaluation
    entries = json.loads((tmp_path / env.ENVIRONMENT_FILE).read_text())
    assert [e.get("start_step", e.get("evaluation")) for e in entries] == [0, "safemap", 40]
