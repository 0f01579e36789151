"""Seeding: one global seed for a run, and stable derived seeds for per-sample random decisions.

Per-sample decisions (which view to drop, which corruption seed to use) must not depend on the batch
composition, the number of data-loader workers or the DDP rank, so they draw from a generator seeded by
:func:`derive_seed` of the run seed and the sample's identity (index, epoch, ...). ``derive_seed`` hashes its
keys with SHA-1, so it is stable across processes and Python versions (unlike ``hash``).
"""

from __future__ import annotations

import hashlib
import os
import random

import numpy as np
import torch

__all__ = ["check_seed", "derive_seed", "get_rng_states", "make_generator", "seed_all", "set_rng_states"]

_MAX_SEED = 2**63 - 1


def check_seed(seed: object, name: str = "seed") -> int:
    """``seed`` as an int; ValueError naming ``name`` unless it is an integer >= 0 (not a bool)."""
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer):
        raise ValueError(f"{name} must be an integer, got {seed!r}")
    seed = int(seed)
    if seed < 0:
        raise ValueError(f"{name} must be non-negative, got {seed}")
    return seed


def seed_all(seed: int, workers: bool = True) -> int:
    """Seed Python, NumPy and torch (and data-loader workers through Lightning's ``PL_SEED_WORKERS``).

    Args:
        seed: non-negative integer.
        workers: let Lightning derive distinct, reproducible seeds for data-loader workers.

    Returns:
        The seed.
    """
    seed = check_seed(seed)
    from lightning.pytorch import seed_everything

    seed_everything(seed % 2**32, workers=workers, verbose=False)
    # seed_everything covers these too; repeated here so the function works without Lightning's side effects.
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)
    os.environ.setdefault("PYTHONHASHSEED", str(seed % 2**32))
    return seed


def derive_seed(seed: int, *keys: object) -> int:
    """A stable seed in ``[0, 2**63)`` derived from ``seed`` and any number of keys (ints, strings).

    ``derive_seed(s, a, b)`` differs from ``derive_seed(s, b, a)`` and from ``derive_seed(s, a)``.
    """
    seed = check_seed(seed)
    h = hashlib.sha1(repr((seed,) + tuple(keys)).encode())
    return int.from_bytes(h.digest()[:8], "little") & _MAX_SEED


def make_generator(seed: int, *keys: object, device: torch.device | str | None = None) -> torch.Generator:
    """A ``torch.Generator`` seeded by :func:`derive_seed` (``seed`` itself when no keys are given)."""
    value = derive_seed(seed, *keys) if keys else check_seed(seed)
    g = torch.Generator(device=device if device is not None else "cpu")
    g.manual_seed(value)
    return g


def get_rng_states() -> dict[str, object]:
    """The global random states of Python, NumPy and torch (CPU), for a checkpoint.

    Only tensors and plain Python values, so the checkpoint loads with ``torch.load(weights_only=True)``.
    """
    kind, keys, pos, has_gauss, cached = np.random.get_state()
    numpy_state = {
        "kind": str(kind),
        "keys": torch.from_numpy(np.asarray(keys, dtype=np.int64)),
        "pos": int(pos),
        "has_gauss": int(has_gauss),
        "cached_gaussian": float(cached),
    }
    return {"python": random.getstate(), "numpy": numpy_state, "torch": torch.get_rng_state()}


def set_rng_states(states: dict[str, object]) -> None:
    """Restore states saved by :func:`get_rng_states` (missing entries are left as they are)."""
    if "python" in states:
        random.setstate(states["python"])  # type: ignore[arg-type]
    if "numpy" in states:
        st = states["numpy"]
        assert isinstance(st, dict)
        keys = np.asarray(
            st["keys"].numpy() if isinstance(st["keys"], torch.Tensor) else st["keys"], dtype=np.uint32
        )
        np.random.set_state((st["kind"], keys, st["pos"], st["has_gauss"], st["cached_gaussian"]))
    if "torch" in states:
        torch.set_rng_state(torch.as_tensor(states["torch"], dtype=torch.uint8))
