"""Small helpers shared by the training stack: seeding, atomic file writes, logging, paths, the machine
setting a run computes on (``utils.environment``).

This package imports nothing else of safemap_geo. Its names load on first use, so that a light user (the
vector evaluator) that needs only the file writers does not import torch.
"""

from __future__ import annotations

from safemap_geo.utils.lazy import lazy_exports

_EXPORTS = {
    "UnsafeFileError": "io",
    "atomic_open": "io",
    "atomic_save_torch": "io",
    "atomic_write_bytes": "io",
    "atomic_write_json": "io",
    "atomic_write_text": "io",
    "load_torch_file": "io",
    "get_logger": "logging",
    "config_dir": "paths",
    "repo_root": "paths",
    "derive_seed": "seeding",
    "make_generator": "seeding",
    "seed_all": "seeding",
    "signature_defaults": "defaults",
}

__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
