"""Where the repository and its Hydra configuration live."""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["config_dir", "repo_root"]


def repo_root() -> Path:
    """The repository root (the package is installed in editable mode from ``src/``)."""
    return Path(__file__).resolve().parents[3]


def config_dir() -> Path:
    """The Hydra configuration directory: ``$SAFEMAP_CONFIG_DIR`` when set, else ``<repo>/conf``."""
    env = os.environ.get("SAFEMAP_CONFIG_DIR")
    path = Path(env).resolve() if env else repo_root() / "conf"
    if not (path / "train.yaml").is_file():
        raise ValueError(
            f"config directory {path} has no train.yaml; set SAFEMAP_CONFIG_DIR to the repository's conf/ folder"
        )
    return path
