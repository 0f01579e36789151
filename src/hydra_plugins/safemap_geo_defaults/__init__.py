"""safemap-geo's Hydra plugin: Hydra imports it on start-up, before any config is composed, and so registers
the ``code`` config nodes (the code's defaults, ``safemap_geo.lit.config_defaults``) the configs build on."""

from hydra.core.config_search_path import ConfigSearchPath
from hydra.plugins.search_path_plugin import SearchPathPlugin

from safemap_geo.lit.config_defaults import register_code_nodes

register_code_nodes()


class SafemapGeoDefaults(SearchPathPlugin):
    """The plugin Hydra discovers; the nodes live in Hydra's ConfigStore, so the search path stays as is."""

    def manipulate_search_path(self, search_path: ConfigSearchPath) -> None:
        """Nothing to add (the ConfigStore is always searched)."""
