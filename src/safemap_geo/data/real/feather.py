"""Feather (Arrow IPC) files of Argoverse 2, read and written with pyarrow (the ``[av2]`` extra): whole
columns as numpy arrays, and the cheap check of the index scan (the file's start and end magic)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from safemap_geo.utils.io import atomic_open

__all__ = ["check_feather", "read_feather", "write_feather"]

#: the magic bytes at the start and the end of an Arrow IPC (feather v2) file
_ARROW_MAGIC = b"ARROW1"


def check_feather(path: Path) -> str | None:
    """None when ``path`` starts and ends with the Arrow IPC magic, else the problem (``missing`` /
    ``corrupt``); reads 12 bytes."""
    n = len(_ARROW_MAGIC)
    try:
        if path.stat().st_size < 2 * n:
            return "corrupt"
        with open(path, "rb") as f:
            head = f.read(n)
            f.seek(-n, 2)
            tail = f.read(n)
    except FileNotFoundError:
        return "missing"
    except OSError:
        return "corrupt"
    return None if head == tail == _ARROW_MAGIC else "corrupt"


def read_feather(path: Path) -> dict[str, np.ndarray]:
    """The columns of a feather file as numpy arrays.

    Raises:
        ValueError: pyarrow is not installed, or the file is missing or unreadable (named).
    """
    try:
        import pyarrow.feather as feather
    except ImportError:  # pragma: no cover - the extra is installed by `make install`
        raise ValueError("Argoverse 2 needs pyarrow: pip install 'safemap-geo[av2]'") from None
    if not path.is_file():
        raise ValueError(f"Argoverse 2: missing file {path}")
    try:
        table = feather.read_table(str(path))
    except Exception as e:  # noqa: BLE001 - any arrow error is a bad file
        raise ValueError(f"Argoverse 2: {path} is not a readable feather file ({type(e).__name__})") from None
    return {name: table.column(name).to_numpy() for name in table.column_names}


def write_feather(path: Path, columns: dict) -> None:
    """Write ``columns`` (name -> list or 1-D array) as a feather v2 file, atomically."""
    import pyarrow as pa
    import pyarrow.feather as feather

    with atomic_open(path, "wb") as f:
        feather.write_feather(pa.table(columns), f)
