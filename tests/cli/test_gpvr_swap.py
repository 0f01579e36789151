"""``safemap-eval eval.gpvr_swap=...`` on a tiny SafeMap checkpoint: every mode writes its own rows."""

from __future__ import annotations

import json

import pytest
from tiny_models import TINY_SAFEMAP_TRAIN

MODES = ("mean", "oracle_covered", "oracle")


@pytest.fixture(scope="module")
def safemap_run(tmp_path_factory, run_cli, tiny_train_overrides):
    run = tmp_path_factory.mktemp("swap") / "safemap"
    run_cli(
        "safemap_geo.cli.train",
        *tiny_train_overrides,
        *TINY_SAFEMAP_TRAIN,
        f"hydra.run.dir={run}",
    )
    return run


def _evaluate(run, out, *overrides):
    import hydra

    from safemap_geo.lit.evaluation import evaluate_checkpoint
    from safemap_geo.utils.paths import config_dir

    args = [
        f"ckpt_path={run}",
        f"paths.output_dir={out}",
        "eval.conditions=[full,missing:CAM_FRONT,missing:CAM_BACK]",
        "eval.num_vis=0",
        "eval.gpvr_swap_mean_batches=2",
        *overrides,
    ]
    with hydra.initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        return evaluate_checkpoint(hydra.compose("eval", overrides=args))


@pytest.mark.slow
def test_each_swap_mode_writes_its_own_rows_and_none_changes_nothing(safemap_run, tmp_path):
    plain = _evaluate(safemap_run, tmp_path / "plain").report["results"]
    none = _evaluate(safemap_run, tmp_path / "none", "eval.gpvr_swap=none").report["results"]
    assert none == plain  # the default: the report unchanged to the last digit
    out = tmp_path / "all"
    _evaluate(safemap_run, out)
    for mode in MODES:
        ev = _evaluate(safemap_run, out, f"eval.gpvr_swap={mode}")
        assert ev.model_name == f"tiny-safemap@{mode}"
    rows = json.loads((out / "report.json").read_text())["results"]
    by = {(r["model"], r["condition"]): r for r in rows}
    assert len(rows) == 4 * 3 and len(by) == 12  # nothing overwritten
    assert {r.get("gpvr_swap") for r in rows} == {None, *MODES}
    for mode in MODES:
        label = f"tiny-safemap@{mode}"
        assert by[(label, "full")]["gpvr_swap"] == mode
        assert by[(label, "full")]["mAP"] == by[("tiny-safemap", "full")]["mAP"]  # no view missing
    table = (out / "report.md").read_text()
    assert all(f"tiny-safemap@{mode}" in table for mode in MODES)


@pytest.mark.slow
def test_swap_errors_are_one_line_user_errors(safemap_run, trained_run, tmp_path, run_cli):
    proc = run_cli(
        "safemap_geo.cli.evaluate",
        f"ckpt_path={trained_run}",
        f"hydra.run.dir={tmp_path / 'a'}",
        "eval.gpvr_swap=oracle",
        check=False,
    )
    assert proc.returncode != 0
    assert "eval.gpvr_swap=oracle" in proc.stderr and "not a SafeMap checkpoint with G-PVR" in proc.stderr
    proc = run_cli(
        "safemap_geo.cli.evaluate",
        f"ckpt_path={safemap_run}",
        f"hydra.run.dir={tmp_path / 'b'}",
        "eval.gpvr_swap=perfect",
        check=False,
    )
    assert proc.returncode != 0 and "eval.gpvr_swap: unknown G-PVR swap mode 'perfect'" in proc.stderr
