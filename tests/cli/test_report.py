import json

import pytest

from safemap_geo.cli.report import main, report


def _write(run_dir, model, maps, overrides=None):
    run_dir.mkdir(parents=True)
    rows = [
        {"model": model, "condition": c, "mAP": m, "AP": {"divider": m, "ped_crossing": m, "boundary": m}}
        for c, m in maps.items()
    ]
    (run_dir / "report.json").write_text(json.dumps({"results": rows, "summary": {}}))
    if overrides is not None:
        (run_dir / ".hydra").mkdir()
        (run_dir / ".hydra" / "overrides.yaml").write_text("".join(f"- {o}\n" for o in overrides))


def test_gathers_a_sweep_and_labels_runs_by_their_overrides(tmp_path, capsys):
    _write(
        tmp_path / "0",
        "safemap",
        {"full": 0.5, "missing:CAM_FRONT": 0.3},
        ["experiment=demo", "ablation=sigma1"],
    )
    _write(
        tmp_path / "1",
        "safemap",
        {"full": 0.6, "missing:CAM_FRONT": 0.4},
        ["experiment=demo", "ablation=sigma3"],
    )
    _write(tmp_path / "base", "baseline", {"full": 0.55, "missing:CAM_FRONT": 0.2})
    assert main([str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "safemap [ablation=sigma1]" in out and "safemap [ablation=sigma3]" in out and "baseline" in out
    data = json.loads((tmp_path / "summary.json").read_text())
    assert {r["model"] for r in data["results"]} == {
        "safemap [ablation=sigma1]",
        "safemap [ablation=sigma3]",
        "baseline",
    }
    assert (tmp_path / "summary.csv").is_file() and (tmp_path / "summary_missing_views.png").is_file()
    # the summary is not picked up by a second gather
    assert main([str(tmp_path), "--out", str(tmp_path / "again")]) == 0
    again = json.loads((tmp_path / "again" / "summary.json").read_text())
    assert len(again["results"]) == 6


def test_errors(tmp_path, capsys):
    assert main([str(tmp_path / "nope")]) == 2
    assert "not a directory" in capsys.readouterr().err
    with pytest.raises(ValueError, match="no report.json"):
        report(tmp_path)
    (tmp_path / "r").mkdir()
    (tmp_path / "r" / "report.json").write_text("{not json")
    assert main([str(tmp_path)]) == 2
    assert "not valid JSON" in capsys.readouterr().err
