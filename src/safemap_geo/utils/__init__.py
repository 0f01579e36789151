"""Small helpers shared by the training stack: seeding, atomic file writes, logging, paths.

This package imports nothing else of safemap_geo.
"""

from safemap_geo.utils.io import (
    UnsafeFileError,
    atomic_open,
    atomic_save_torch,
    atomic_write_bytes,
    atomic_write_json,
    atomic_write_text,
    load_torch_file,
)
from safemap_geo.utils.logging import get_logger
from safemap_geo.utils.paths import config_dir, repo_root
from safemap_geo.utils.seeding import derive_seed, make_generator, seed_all

__all__ = [
    "UnsafeFileError",
    "atomic_open",
    "atomic_save_torch",
    "atomic_write_bytes",
    "atomic_write_json",
    "atomic_write_text",
    "config_dir",
    "derive_seed",
    "get_logger",
    "load_torch_file",
    "make_generator",
    "repo_root",
    "seed_all",
]
