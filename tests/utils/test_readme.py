"""Every console command of the README's code blocks names an installed script, and the Hydra ones compose:
an override that names no config group or key fails here, not in a user's shell."""

from __future__ import annotations

import re
import shlex
import tomllib
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra

from safemap_geo.utils.paths import config_dir

REPO = Path(__file__).resolve().parents[2]
#: console script -> its Hydra config (the scripts not listed here take argparse options)
HYDRA_CONFIGS = {
    "safemap-train": "train",
    "safemap-eval": "eval",
    "safemap-gen": "gen",
    "safemap-export": "export",
    "safemap-export-onnx": "export_onnx",
}


def _readme_commands() -> list[list[str]]:
    text = (REPO / "README.md").read_text()
    blocks = re.findall(r"```(?:bash|sh)?\n(.*?)```", text, flags=re.S)
    commands = []
    for block in blocks:
        for line in block.splitlines():
            line = line.split("  #")[0].strip()
            if line.startswith(".venv/bin/safemap-"):
                commands.append(shlex.split(line.removeprefix(".venv/bin/")))
    return commands


def test_the_readme_has_commands():
    assert len(_readme_commands()) >= 8


@pytest.mark.parametrize("argv", _readme_commands(), ids=lambda a: " ".join(a)[:60])
def test_readme_command_names_a_script_and_composes(argv):
    scripts = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["scripts"]
    assert argv[0] in scripts, f"{argv[0]} is not a console script of pyproject.toml"
    if argv[0] not in HYDRA_CONFIGS:
        return
    overrides = [a for a in argv[1:] if a != "-m"]
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(str(config_dir()), version_base="1.3"):
            cfg = compose(HYDRA_CONFIGS[argv[0]], overrides=overrides, return_hydra_config=True)
    finally:
        GlobalHydra.instance().clear()
    for override in overrides:
        key, _, value = override.partition("=")
        if "." in key and not key.startswith("hydra."):  # a set value reads back (a group choice has no dot)
            from omegaconf import OmegaConf

            assert OmegaConf.select(cfg, key) is not None, f"{override}: {key} is not in the composed config"
