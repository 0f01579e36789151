"""Package layout for setuptools (the metadata is in pyproject.toml).

The Hydra configs live in the repository's top-level ``conf/`` and nowhere else. ``package_dir`` maps
the package ``safemap_geo.conf`` onto that folder, so a wheel (or sdist) carries every ``*.yaml`` under
``safemap_geo/conf/`` with no copy step to forget; ``safemap_geo.utils.paths.config_dir`` finds them there
in an installed package, and ``conf/`` itself in a source checkout.
"""

from setuptools import find_packages, setup

setup(
    # hydra_plugins.safemap_geo_defaults: the Hydra plugin that registers the code's config defaults
    packages=[*find_packages("src"), "hydra_plugins.safemap_geo_defaults", "safemap_geo.conf"],
    package_dir={"": "src", "safemap_geo.conf": "conf"},
    package_data={"safemap_geo": ["py.typed", "data/resources/*.json"], "safemap_geo.conf": ["*.yaml", "**/*.yaml"]},
    include_package_data=False,
)
