"""Tables rebuilt from committed per-scene CSV results (study/rebuild.py, cli/rebuild_tables.py)."""

from __future__ import annotations

import csv
import shutil
import statistics
from pathlib import Path

import numpy as np
import pytest

from safemap_geo.cli import rebuild_tables

DATA = Path(__file__).parent / "data"


def _voc_ap(tp: list[bool], num_gt: int) -> float:
    """VOC 'area' AP of TP flags in rank order (the precision envelope over recall), written out plainly."""
    hits, recall, precision = 0, [0.0], [0.0]
    for k, t in enumerate(tp, start=1):
        hits += t
        recall.append(hits / num_gt)
        precision.append(hits / k)
    recall.append(1.0)
    precision.append(0.0)
    for i in range(len(precision) - 2, -1, -1):
        precision[i] = max(precision[i], precision[i + 1])
    return sum((recall[i + 1] - recall[i]) * precision[i + 1] for i in range(len(recall) - 1))


def _map(folder: Path, file: str, condition: str) -> float:
    """mAP (%) of one run and condition, straight from the CSV text: per class the mean AP over thresholds
    of the rows in file order, then the mean over classes with GT."""
    with open(folder / "gt.csv", newline="") as fh:
        gt = list(csv.DictReader(fh))
    classes = [k for k in gt[0] if k.startswith("gt")]
    with open(folder / "runs.csv", newline="") as fh:
        run = next(r for r in csv.DictReader(fh) if r["file"] == file)
    c = str(run["conditions"].split(";").index(condition))
    with open(folder / file, newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if r["c"] == c]
    aps = []
    for c, key in enumerate(classes):
        num_gt = sum(int(g[key]) for g in gt)
        if num_gt == 0:
            continue
        mine = [r["tp"] for r in rows if int(r["label"]) == c]
        thresholds = len(mine[0]) if mine else 1
        aps.append(statistics.fmean(_voc_ap([t[i] == "1" for t in mine], num_gt) for i in range(thresholds)))
    return 100 * statistics.fmean(aps)


def _cell(text: str, first: str, column: str) -> str:
    lines = [line for line in text.splitlines() if line.startswith("|")]
    head = [h.strip() for h in lines[0].strip("|").split("|")]
    row = next(line for line in lines if line.strip("| ").startswith(first))
    return [c.strip() for c in row.strip("|").split("|")][head.index(column)]


@pytest.fixture
def report(tmp_path):
    shutil.copytree(DATA / "scenes", tmp_path / "scenes")
    shutil.copy(DATA / "report.md", tmp_path / "report.md")
    return tmp_path / "report.md"


def test_rebuilt_cells_match_the_map_computed_from_the_csv_text(report, capsys):
    assert rebuild_tables.main([str(report)]) == 0
    assert "rebuilt:" in capsys.readouterr().out
    text = report.read_text()
    folder = report.parent / "scenes"
    missing = ("missing:CAM_BACK", "missing:CAM_FRONT")
    per_seed = {
        m: [statistics.fmean(_map(folder, f"{m}-s{s}.csv", c) for c in missing) for s in (0, 1, 2)]
        for m in ("safemap-image", "informed-maskaug")
    }
    arms = text.split("<!-- rebuilt: arms")[1]
    full = statistics.fmean(_map(folder, f"safemap-image-s{s}.csv", "full") for s in (0, 1, 2))
    assert float(_cell(arms, "safemap-image", "full")) == pytest.approx(full, abs=0.006)
    assert float(_cell(arms, "informed-maskaug", "missing")) == pytest.approx(
        statistics.fmean(per_seed["informed-maskaug"]), abs=0.006
    )
    diffs = np.subtract(per_seed["safemap-image"], per_seed["informed-maskaug"])
    cell = _cell(text, "safemap-image − informed-maskaug", "a − b")
    assert cell == f"{diffs.mean():+.1f} ± {np.std(diffs, ddof=1):.1f}"
    interval = _cell(text, "safemap-image − informed-maskaug", "seeds and scenes, 95 %")
    lo, hi = (float(x) for x in interval.split("]")[0].strip("[").split(","))
    assert lo < diffs.mean() < hi and hi - lo > 2 * 4.30 * np.std(diffs, ddof=1) / np.sqrt(3) - 0.2


def test_check_reports_a_stale_table_and_a_rebuilt_one_as_current(report):
    assert rebuild_tables.main(["--check", str(report)]) == 1  # the fixture's blocks are empty
    assert rebuild_tables.main([str(report)]) == 0
    assert rebuild_tables.main(["--check", str(report)]) == 0
    first = report.read_text()
    assert rebuild_tables.main([str(report)]) == 0 and report.read_text() == first  # deterministic
    report.write_text(first.replace("| safemap-image |", "| safemap-image | 99.99 |", 1))
    assert rebuild_tables.main(["--check", str(report)]) == 1


def test_user_errors_are_one_line(report, tmp_path, capsys):
    bad = tmp_path / "bad.md"
    bad.write_text("<!-- rebuilt: nosuch data=scenes -->\n<!-- /rebuilt -->\n")
    with pytest.raises(SystemExit) as exc:
        rebuild_tables.main([str(bad)])
    assert exc.value.code == 2 and "unknown kind 'nosuch'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        rebuild_tables.main(["--export", str(tmp_path), "--to", str(tmp_path / "out")])
    assert "no matches_*.npz" in capsys.readouterr().err


def test_arms_models_pick_the_rows_in_their_order_and_name_an_absent_one(report, tmp_path, capsys):
    """A dated report pins its models: more runs added to the folder later leave its table as it was."""
    pinned = tmp_path / "pinned.md"
    pinned.write_text(
        "<!-- rebuilt: arms data=scenes kinds=full models=informed-maskaug,safemap-image -->\n"
        "<!-- /rebuilt -->\n"
    )
    assert rebuild_tables.main([str(pinned)]) == 0
    rows = [line for line in pinned.read_text().splitlines() if line.startswith("| ") and "model" not in line]
    assert [r.split("|")[1].strip() for r in rows] == ["informed-maskaug", "safemap-image"]
    pinned.write_text("<!-- rebuilt: arms data=scenes models=nosuch -->\n<!-- /rebuilt -->\n")
    with pytest.raises(SystemExit) as exc:
        rebuild_tables.main([str(pinned)])
    assert exc.value.code == 2 and "models not in the per-scene folder: ['nosuch']" in capsys.readouterr().err


def test_pairs_keep_every_entry_the_study_lists_for_a_pair(report, tmp_path):
    study = tmp_path / "two_cameras.yaml"
    study.write_text(
        "arms:\n"
        "  - {name: safemap-image, experiment: robust_safemap}\n"
        "  - {name: informed-maskaug, experiment: robust_maskaug}\n"
        "compare:\n"
        "  - {a: safemap-image, b: informed-maskaug, conditions: ['missing:CAM_FRONT']}\n"
        "  - {a: safemap-image, b: informed-maskaug, conditions: ['missing:CAM_BACK']}\n"
    )
    doc = tmp_path / "pairs.md"
    doc.write_text(
        f"<!-- rebuilt: comparisons data=scenes study={study} pairs=safemap-image/informed-maskaug "
        "replicates=50 -->\n<!-- /rebuilt -->\n"
    )
    assert rebuild_tables.main([str(doc)]) == 0
    lines = [line for line in doc.read_text().splitlines() if line.startswith("| safemap-image")]
    assert len(lines) == 2
    assert "missing:CAM_FRONT" in lines[0] and "missing:CAM_BACK" in lines[1]


def test_seeds_read_those_seeds_only_and_refuse_absent_or_malformed_ones(report, tmp_path, capsys):
    """A report of the first seed keeps its tables when the folder gains the later seeds."""
    doc = tmp_path / "first_seed.md"
    doc.write_text(
        "<!-- rebuilt: arms data=scenes kinds=full seeds=0 -->\n<!-- /rebuilt -->\n"
        "<!-- rebuilt: comparisons data=scenes study=decisive pairs=safemap-image/informed-maskaug seeds=0 "
        "replicates=50 -->\n<!-- /rebuilt -->\n"
    )
    assert rebuild_tables.main([str(doc)]) == 0
    text = doc.read_text()
    scenes = tmp_path / "scenes"
    assert _cell(text, "safemap-image", "full") == f"{_map(scenes, 'safemap-image-s0.csv', 'full'):.2f}"
    assert _cell(text, "safemap-image", "draws") == "1"
    comparison = next(line for line in text.splitlines() if line.startswith("| safemap-image −"))
    assert comparison.rstrip(" |").endswith("| 1")  # one seed paired
    for seeds, message in (("7", "no run of seeds [7]"), ("x", "seeds= takes integers, got 'x'")):
        doc.write_text(f"<!-- rebuilt: arms data=scenes seeds={seeds} -->\n<!-- /rebuilt -->\n")
        with pytest.raises(SystemExit) as exc:
            rebuild_tables.main([str(doc)])
        assert exc.value.code == 2 and message in capsys.readouterr().err
