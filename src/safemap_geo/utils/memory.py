"""Process memory housekeeping.

glibc's malloc raises its mmap threshold dynamically each time a large block is freed, after which large
temporary buffers (a batch's images under a corruption, filter outputs) come from the heap, where
fragmentation keeps the resident size growing: a 200-scene evaluation under the 24 MapBench corruptions grew
to ~6.7 GB. :func:`release_free_memory` (``malloc_trim``) once per evaluated batch hands the freed heap back
(measured on 24 scenes x 24 corruptions: resident 1.20 -> 0.62 GB after six batches, peak 1.26 -> 0.96 GB,
wall time within noise, 70.9 vs 73.8 s). Fixing the threshold instead (``mallopt``) also keeps memory flat but
made the same evaluation 45 % slower, so it is not used.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

__all__ = ["release_free_memory"]

_LIBC = None


def release_free_memory() -> bool:
    """Return freed heap memory to the system (glibc ``malloc_trim(0)``); False (a no-op) off glibc/Linux."""
    global _LIBC
    if not sys.platform.startswith("linux"):
        return False
    try:
        if _LIBC is None:
            _LIBC = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        return bool(_LIBC.malloc_trim(0))
    except (OSError, AttributeError):  # musl or another libc without malloc_trim
        return False
