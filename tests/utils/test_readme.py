"""The README's code blocks work: every console command names an installed script and the Hydra ones compose
(an override that names no config group or key fails here, not in a user's shell), every `make` target it
names is a target of the Makefile, and every Python block runs."""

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


def _blocks(text: str) -> list[tuple[str, str]]:
    """(language, body) of each fenced code block, in order."""
    return re.findall(r"^```(\w*)\n(.*?)^```\s*$", text, flags=re.S | re.M)


def _shell_lines(text: str) -> list[str]:
    lines = []
    for lang, body in _blocks(text):
        if lang in ("", "bash", "sh"):
            lines += [line.split("  #")[0].strip() for line in body.splitlines()]
    return [line for line in lines if line]


def _readme() -> str:
    return (REPO / "README.md").read_text()


def _readme_commands(text: str | None = None) -> list[list[str]]:
    lines = _shell_lines(_readme() if text is None else text)
    return [
        shlex.split(line.removeprefix(".venv/bin/"))
        for line in lines
        if line.startswith(".venv/bin/safemap-")
    ]


def _readme_make_targets(text: str | None = None) -> list[str]:
    lines = _shell_lines(_readme() if text is None else text)
    return [shlex.split(line)[1] for line in lines if line.startswith("make ")]


def _readme_python(text: str | None = None) -> list[str]:
    return [body for lang, body in _blocks(_readme() if text is None else text) if lang == "python"]


def _makefile_targets() -> set[str]:
    return set(re.findall(r"^([A-Za-z][\w-]*)\s*:(?!=)", (REPO / "Makefile").read_text(), flags=re.M))


def test_the_readme_has_commands_make_targets_and_python():
    assert len(_readme_commands()) >= 8
    assert {"demo", "test", "test-fast", "bench", "lint", "study"} <= set(_readme_make_targets())
    assert _readme_python()


def test_the_block_parser_sees_each_block_once():
    text = (
        "```bash\nmake demo  # x\n.venv/bin/safemap-train a=1\n```\n\nprose\n\n"
        "```python\nprint(1)\n```\n\n```\n.venv/bin/safemap-eval b=2\n```\n"
    )
    assert _readme_commands(text) == [["safemap-train", "a=1"], ["safemap-eval", "b=2"]]
    assert _readme_make_targets(text) == ["demo"]
    assert _readme_python(text) == ["print(1)\n"]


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


@pytest.mark.parametrize("target", _readme_make_targets())
def test_readme_make_target_is_in_the_makefile(target):
    assert target in _makefile_targets(), f"make {target}: no such target in the Makefile"


@pytest.mark.parametrize("code", _readme_python(), ids=lambda c: c.splitlines()[-1][:40])
def test_readme_python_runs(code, capsys):
    exec(compile(code, "README.md", "exec"), {"__name__": "__readme__"})
    out = capsys.readouterr().out.strip().splitlines()
    assert out and 0.0 <= float(out[-1]) <= 1.0  # the example prints an mAP
