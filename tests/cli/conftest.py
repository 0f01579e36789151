from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def trained_run(tmp_path_factory, run_cli, tiny_train_overrides) -> Path:
    """A tiny finished training run (2 steps, validated at step 2): its run directory."""
    run_dir = tmp_path_factory.mktemp("trained") / "run"
    run_cli(
        "safemap_geo.cli.train",
        *tiny_train_overrides,
        "trainer.max_steps=2",
        "trainer.val_check_interval=2",
        "model_name=tiny",
        f"hydra.run.dir={run_dir}",
    )
    return run_dir
