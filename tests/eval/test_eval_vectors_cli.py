"""safemap-eval-vectors: JSON in, table out; malformed files give a clear error."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from safemap_geo.cli.eval_vectors import main
from safemap_geo.eval.report import load_report
from safemap_geo.eval.vector_files import samples_to_json


def _scene():
    g = [np.array([[0.0, 0.0], [10.0, 0.0]]), np.array([[0.0, 5.0], [10.0, 5.0], [12.0, 8.0]])]
    gts = [{"token": "a", "pts": g, "labels": [0, 2]}, {"token": "b", "pts": [g[0] + 3], "labels": [0]}]
    preds = [
        {"token": "b", "pts": [g[0] + 3.2], "labels": [0], "scores": [0.7]},
        {"token": "a", "pts": [g[0] + 0.1, g[1]], "labels": [0, 2], "scores": [0.9, 0.8]},
    ]
    return preds, gts


def _write(tmp_path, name, doc):
    path = tmp_path / name
    path.write_text(json.dumps(doc))
    return path


def test_cli_prints_table_and_writes_report(tmp_path, capsys):
    preds, gts = _scene()
    p = _write(tmp_path, "pred.json", samples_to_json(preds))
    g = _write(tmp_path, "gt.json", samples_to_json(gts))
    out = tmp_path / "res" / "report.json"
    assert main([str(p), str(g), "--out", str(out), "--model", "m1"]) == 0
    text = capsys.readouterr().out
    assert "2 samples" in text and "AP@0.5" in text and "mAP" in text
    report = load_report(out)
    assert report["results"][0]["model"] == "m1" and report["results"][0]["condition"] == "full"
    # tokens pair b's shifted prediction (0.2 m off) with b's GT: every class present is perfect
    assert report["results"][0]["mAP"] == 1.0
    assert report["metrics"]["AP_thr"]["divider"]["0.5"] == 1.0


def test_cli_reads_bare_lists_names_and_maptr_layout(tmp_path, capsys):
    preds, gts = _scene()
    preds = [preds[1], preds[0]]  # positional order
    for s in preds:
        s.pop("token")
    for s in gts:
        s.pop("token")
    doc = samples_to_json(preds)["samples"]
    doc[0]["labels"] = ["divider", "boundary"]
    g = _write(tmp_path, "gt.json", samples_to_json(gts)["samples"])
    assert main([str(_write(tmp_path, "p.json", doc)), str(g)]) == 0
    maptr = {
        "results": {
            str(i): {
                "vectors": [
                    {"pts": np.asarray(pt).tolist(), "type": int(lab), "confidence_level": float(sc)}
                    for pt, lab, sc in zip(s["pts"], s["labels"], s["scores"])
                ]
            }
            for i, s in enumerate(samples_to_json(preds)["samples"])
        }
    }
    assert main([str(_write(tmp_path, "maptr.json", maptr)), str(g)]) == 0
    assert capsys.readouterr().out.count("mAP") == 2


@pytest.mark.parametrize(
    ("mutate", "match"),
    [
        (lambda d: d["samples"][1].pop("scores"), r"predictions\[1\] \(token 'a'\).*missing key"),
        (lambda d: d["samples"][1]["pts"][0].__setitem__(1, [1.0]), r"token 'a'.*instance 0"),
        (lambda d: d["samples"][1]["labels"].__setitem__(0, 9), r"token 'a'.*unknown label 9"),
        (lambda d: d["samples"][1]["labels"].__setitem__(0, "tree"), r"unknown label 'tree'"),
        (lambda d: d["samples"][1]["pts"][0].__setitem__(0, [float("nan"), 0.0]), r"token 'a'.*non-finite"),
        (lambda d: d["samples"][0].__setitem__("token", "zzz"), r"not in the ground truth"),
    ],
)
def test_cli_malformed_input(tmp_path, capsys, mutate, match):
    preds, gts = _scene()
    doc = samples_to_json(preds)
    mutate(doc)
    p = tmp_path / "pred.json"
    p.write_text(json.dumps(doc, allow_nan=True))
    g = _write(tmp_path, "gt.json", samples_to_json(gts))
    assert main([str(p), str(g)]) == 2
    err = capsys.readouterr().err
    assert "error" in err
    assert re.search(match, err), err


def test_cli_not_json_and_missing_file(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text("{")
    assert main([str(bad), str(bad)]) == 2
    assert "not valid JSON" in capsys.readouterr().err
    assert main([str(tmp_path / "none.json"), str(bad)]) == 2


def test_console_module_runs(tmp_path, run_cli):
    preds, gts = _scene()
    p = _write(tmp_path, "pred.json", samples_to_json(preds))
    g = _write(tmp_path, "gt.json", samples_to_json(gts))
    proc = run_cli("safemap_geo.cli.eval_vectors", str(p), str(g), timeout=120)
    assert "mAP" in proc.stdout


def test_align_samples_by_token_and_position():
    from safemap_geo.eval.vector_files import align_samples

    gts = [{"token": t, "pts": [], "labels": []} for t in ("a", "b", "c")]
    preds = [
        {"token": "c", "pts": [], "labels": [], "scores": []},
        {"token": "a", "pts": [], "labels": [], "scores": []},
    ]
    aligned = align_samples(preds, gts)
    assert [p["token"] for p in aligned] == ["a", "b", "c"] and aligned[1]["labels"] == []
    with pytest.raises(ValueError, match="duplicate token 'a'"):
        align_samples(preds + [preds[1]], gts)
    untokened = [{"pts": [], "labels": [], "scores": []}]
    with pytest.raises(ValueError, match="1 prediction samples but 3"):
        align_samples(untokened, gts)
    assert align_samples(untokened * 3, gts) == untokened * 3


def test_load_samples_round_trip(tmp_path):
    from safemap_geo.eval.vector_files import load_samples

    preds, _ = _scene()
    path = _write(tmp_path, "p.json", samples_to_json(preds, class_names=("lane", "crossing", "edge")))
    samples, names = load_samples(path)
    assert names == ("lane", "crossing", "edge")
    assert samples[1]["token"] == "a" and samples[1]["labels"] == [0, 2]
    np.testing.assert_allclose(samples[1]["pts"][1], preds[1]["pts"][1])
    with pytest.raises(ValueError, match="expected a list of samples"):
        load_samples(_write(tmp_path, "x.json", {"foo": 1}))
