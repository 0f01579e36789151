"""Reports: rows -> JSON / markdown / CSV / PNG, summaries, loading and gathering."""

from __future__ import annotations

import csv
import io
import json

import pytest

from safemap_geo.eval.report import (
    Condition,
    format_metrics,
    gather_reports,
    load_report,
    parse_condition,
    plot_corruptions,
    plot_missing_views,
    plot_random_k,
    rows_to_csv,
    rows_to_markdown,
    summarize,
    write_report,
)

CAMS = ("CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_BACK")


def row(model, condition, m, **extra):
    return {
        "model": model,
        "condition": condition,
        "mAP": m,
        "AP": {"divider": m, "ped_crossing": m / 2, "boundary": min(1.0, m * 1.2)},
        **extra,
    }


@pytest.fixture
def rows():
    out = []
    for model, full in (("baseline", 0.5), ("safemap", 0.55)):
        out.append(row(model, "full", full))
        out += [row(model, f"missing:{c}", full - 0.1 - 0.02 * i) for i, c in enumerate(CAMS)]
        out += [row(model, f"random:{k}", full - 0.08 * k) for k in (1, 2, 3)]
        for j, sev in enumerate(("easy", "moderate", "hard")):
            out.append(row(model, f"corruption:fog:{sev}", full - 0.05 * (j + 1)))
            out.append(row(model, f"corruption:snow:{sev}", full - 0.1 * (j + 1)))
    return out


def test_parse_condition():
    assert parse_condition("full").kind == "full"
    assert parse_condition("missing:CAM_FRONT") == Condition("missing", camera="CAM_FRONT")
    assert parse_condition("random:2") == Condition("random", k=2)
    assert parse_condition("corruption:low_light:hard") == Condition(
        "corruption", corruption="low_light", severity="hard"
    )
    for text in ("full", "persistent:CAM_BACK", "persistent-random:3", "corruption:fog:easy"):
        assert str(parse_condition(text)) == text
    for bad in ("", "missing:", "random:x", "corruption:fog:extreme", "fully", "corruption:fog"):
        with pytest.raises(ValueError, match="unknown condition"):
            parse_condition(bad)


def test_summarize(rows):
    s = summarize(rows)
    b, m = s["baseline"], s["safemap"]
    assert b["full"] == 0.5 and b["runs"] == len(rows) // 2
    assert b["missing_mean"] == pytest.approx(0.5 - 0.1 - 0.02)
    assert b["missing_mRR"] == pytest.approx((0.5 - 0.12) / 0.5)
    assert b["random"] == {"1": pytest.approx(0.42), "2": pytest.approx(0.34), "3": pytest.approx(0.26)}
    assert b["random_mean"] == pytest.approx(0.34)
    fog_rr = (0.45 + 0.40 + 0.35) / (3 * 0.5)
    snow_rr = (0.4 + 0.3 + 0.2) / (3 * 0.5)
    assert b["corruption_mRR"] == pytest.approx((fog_rr + snow_rr) / 2)
    assert b["corruption_mCE"] == pytest.approx(1.0)  # the baseline against itself
    assert m["corruption_mCE"] < 1.0


def test_summarize_averages_runs_and_handles_absent_conditions():
    s = summarize([row("a", "full", 0.4, seed=0), row("a", "full", 0.6, seed=1)])["a"]
    assert s["full"] == pytest.approx(0.5) and s["runs"] == 2
    assert s["missing_mean"] is None and s["random_mean"] is None and s["corruption_mCE"] is None


def test_markdown_pivot(rows):
    md = rows_to_markdown(rows + [row("safemap", "full", 0.57, seed=1)])
    pivot = md.split("### AP per class")[0]
    assert "| condition | baseline | safemap |" in pivot
    assert "| full | 50.0 | 56.0 ± 1.4 (2) |" in pivot  # 0.55, 0.57: sample std 1.4 points
    lines = [ln for ln in pivot.splitlines() if ln.startswith("| ")]
    order = [ln.split("|")[1].strip() for ln in lines[1:]]
    assert order[0] == "full" and order[1] == "missing:CAM_FRONT" and order[4] == "random:1"
    assert order[7:10] == ["corruption:fog:easy", "corruption:fog:moderate", "corruption:fog:hard"]
    assert "| baseline | full | 50.0 | 50.0 | 25.0 | 60.0 |" in md


def test_csv_round_trip(rows):
    text = rows_to_csv([{**r, "seed": 3} for r in rows])
    records = list(csv.DictReader(io.StringIO(text)))
    assert len(records) == len(rows)
    assert list(records[0]) == [
        "model",
        "condition",
        "mAP",
        "AP_divider",
        "AP_ped_crossing",
        "AP_boundary",
        "seed",
    ]
    assert float(records[0]["mAP"]) == rows[0]["mAP"] and records[0]["seed"] == "3"


def test_write_and_load_report(tmp_path, rows):
    paths = write_report(rows, tmp_path / "out", plots=True)
    assert {"json", "md", "csv", "missing_views", "random_k", "corruptions"} <= set(paths)
    for p in paths.values():
        assert p.exists() and p.stat().st_size > 0
    assert not list((tmp_path / "out").glob("*.tmp"))
    data = json.loads(paths["json"].read_text())
    assert set(data) == {"results", "summary"} and data["results"] == rows
    loaded = load_report(tmp_path / "out")
    assert loaded["results"] == rows and loaded["summary"]["safemap"]["full"] == 0.55
    assert "Robustness summary" in paths["md"].read_text()
    assert paths["missing_views"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_write_report_custom_stem_and_summary(tmp_path):
    paths = write_report([row("m", "full", 0.3)], tmp_path, summary={"note": "x"}, stem="sweep")
    assert paths["json"].name == "sweep.json"
    assert json.loads(paths["json"].read_text())["summary"] == {"note": "x"}


def test_plots_skip_without_their_conditions(tmp_path):
    only_full = [row("m", "full", 0.3)]
    assert plot_missing_views(only_full, tmp_path / "a.png") is None
    assert plot_random_k(only_full, tmp_path / "b.png") is None
    assert plot_corruptions(only_full, tmp_path / "c.png") is None
    assert not list(tmp_path.iterdir())


def test_gather_reports(tmp_path):
    write_report([row("a", "full", 0.3)], tmp_path / "sweep" / "0")
    write_report([row("b", "full", 0.4), row("b", "random:1", 0.2)], tmp_path / "sweep" / "1" / "nested")
    gathered = gather_reports(tmp_path / "sweep")
    assert [(r["model"], r["run"]) for r in gathered] == [("a", "0"), ("b", "1/nested"), ("b", "1/nested")]
    with pytest.raises(ValueError, match="not a directory"):
        gather_reports(tmp_path / "nope")


@pytest.mark.parametrize(
    ("bad", "match"),
    [
        ({"condition": "full", "mAP": 0.5}, r"row 0: missing key.*model"),
        ({"model": "m", "condition": "sometimes", "mAP": 0.5}, r"row 0: unknown condition"),
        ({"model": "m", "condition": "full", "mAP": 50.0}, r"row 0: mAP must be a fraction"),
        (
            {"model": "m", "condition": "full", "mAP": 0.5, "AP": {"divider": float("nan")}},
            r"AP\['divider'\]",
        ),
    ],
)
def test_bad_rows(tmp_path, bad, match):
    with pytest.raises(ValueError, match=match):
        write_report([bad], tmp_path)


def test_load_report_errors(tmp_path):
    (tmp_path / "report.json").write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        load_report(tmp_path)
    (tmp_path / "report.json").write_text(json.dumps({"rows": []}))
    with pytest.raises(ValueError, match="results"):
        load_report(tmp_path / "report.json")


def test_format_metrics():
    result = {
        "thresholds": [0.5, 1.0],
        "class_names": ["divider"],
        "AP_thr": {"divider": {0.5: 0.25, 1.0: 0.75}},
        "AP": {"divider": 0.5},
        "mAP_thr": {0.5: 0.25, 1.0: 0.75},
        "mAP": 0.5,
        "num_gts": {"divider": 4},
        "num_preds": {"divider": 9},
    }
    text = format_metrics(result)
    assert "AP@0.5" in text and "AP@1" in text
    assert text.splitlines()[2].split() == ["divider", "4", "9", "25.0", "75.0", "50.0"]
    assert text.splitlines()[-1].split() == ["mAP", "25.0", "75.0", "50.0"]


def test_summarize_pools_seeds_with_their_spread():
    rows = []
    for seed, (full, miss) in enumerate(((0.6, 0.5), (0.8, 0.6))):
        rows += [row("safemap", "full", full, seed=seed)]
        rows += [row("safemap", f"missing:{c}", miss, seed=seed) for c in CAMS]
    rows += [row("solo", "full", 0.5, seed=0), row("solo", f"missing:{CAMS[0]}", 0.4, seed=0)]
    s = summarize(rows)
    assert s["safemap"]["seeds"] == [0, 1]
    # the sample standard deviation over seeds: for two seeds |a - b| / sqrt(2)
    half = 2**-0.5
    assert s["safemap"]["full"] == pytest.approx(0.7)
    assert s["safemap"]["std"]["full"] == pytest.approx(0.2 * half)
    assert s["safemap"]["missing_mean"] == pytest.approx(0.55)
    assert s["safemap"]["std"]["missing_mean"] == pytest.approx(0.1 * half)
    # missing mRR is summarised per seed: (0.5/0.6, 0.6/0.8) -> std of the two ratios
    assert s["safemap"]["std"]["missing_mRR"] == pytest.approx(abs(0.5 / 0.6 - 0.75) * half)
    assert s["safemap"]["std"]["random_mean"] is None
    assert "seeds" not in s["solo"]
    from safemap_geo.eval.report import summary_to_markdown

    md = summary_to_markdown(s)
    assert "| safemap | 70.0 ± 14.1 | 55.0 ± 7.1 |" in md and md.splitlines()[2].endswith("seeds |")


def test_seed_ratios_use_each_seeds_own_full_view_map():
    """Corruptions evaluated on one seed only: its mRR uses that seed's full mAP, not the pooled one."""
    rows = [row("m", "full", 0.8, seed=0), row("m", "full", 0.6, seed=1)]
    rows += [row("m", f"corruption:fog:{sev}", 0.4, seed=0) for sev in ("easy", "moderate", "hard")]
    s = summarize(rows)["m"]
    assert s["full"] == pytest.approx(0.7)
    assert s["corruption_mRR"] == pytest.approx(0.5)  # 0.4 / 0.8, seed 0's own
    assert s["std"]["corruption_mRR"] is None and s["std"]["full"] == pytest.approx(0.2 * 2**-0.5)


def test_a_report_from_someone_else_is_data(tmp_path):
    """A ``_target_`` or a path inside a report is kept as a string: nothing is built, opened or followed."""
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    row = {
        "model": "m",
        "condition": "full",
        "mAP": 0.5,
        "AP": {"divider": 0.5},
        "extra": {"_target_": "io.open", "_args_": [str(victim), "w"]},
        "ckpt": str(tmp_path / "elsewhere"),
    }
    (tmp_path / "report.json").write_text(
        json.dumps({"results": [row], "summary": {"_target_": "os.remove"}})
    )
    report = load_report(tmp_path)
    assert report["results"][0]["extra"] == row["extra"] and report["summary"] == {"_target_": "os.remove"}
    assert victim.read_text() == "precious" and sorted(p.name for p in tmp_path.iterdir()) == [
        "report.json",
        "victim.txt",
    ]
