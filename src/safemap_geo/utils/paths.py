"""Where the repository and its Hydra configuration live.

The configs' one source is the repository's ``conf/``; a wheel ships the same files as the package data
``safemap_geo/conf`` (setup.py maps that package onto ``conf/``). Users add their own config folders to
Hydra's search path (``hydra.searchpath=[file:///path/to/my_conf]``, docs/ARCHITECTURE.md) rather than
editing these.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["config_dir", "packaged_config_dir", "repo_root"]


def repo_root() -> Path:
    """The repository root of a source checkout (``src/safemap_geo/utils/paths.py`` three levels up)."""
    return Path(__file__).resolve().parents[3]


def packaged_config_dir() -> Path:
    """``safemap_geo/conf`` beside the installed package (it exists in a wheel install, not in ``src/``)."""
    return Path(__file__).resolve().parents[1] / "conf"


def config_dir() -> Path:
    """The Hydra configuration directory.

    In order: ``$SAFEMAP_CONFIG_DIR`` when set; the configs installed with the package
    (:func:`packaged_config_dir`, a wheel); ``<repo>/conf`` (a source checkout or an editable install).

    Raises:
        ValueError: the chosen directory has no ``train.yaml``.
    """
    env = os.environ.get("SAFEMAP_CONFIG_DIR")
    if env:
        path = Path(env).expanduser().resolve()
    elif (packaged_config_dir() / "train.yaml").is_file():
        path = packaged_config_dir()
    else:
        path = repo_root() / "conf"
    if not (path / "train.yaml").is_file():
        raise ValueError(
            f"config directory {path} has no train.yaml; set SAFEMAP_CONFIG_DIR to a folder with the "
            "safemap-geo configs (the repository's conf/), or reinstall the package"
        )
    return path
