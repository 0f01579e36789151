"""The package's Hydra plugin is discovered, so every config composes on the code's defaults."""

from hydra.core.plugins import Plugins
from hydra.plugins.search_path_plugin import SearchPathPlugin


def test_hydra_discovers_the_code_defaults_plugin():
    names = [p.__name__ for p in Plugins.instance().discover(SearchPathPlugin)]
    assert "SafemapGeoDefaults" in names, (
        f"Hydra found the search-path plugins {names}: install the package with `make install` "
        "(an editable install needs --config-settings editable_mode=compat)"
    )
