"""Split schemes of the real data sets: which scenes (nuScenes) or logs (Argoverse 2) a split holds.

``official``: the data sets' own splits (nuScenes' scene lists, ``resources/nuscenes_splits.json``; AV2's
``train/``, ``val/``, ``test/`` folders). ``disjoint``: StreamMapNet's geographically disjoint ``train`` /
``val`` lists (``resources/nuscenes_splits_disjoint.json``, ``resources/av2_splits_disjoint.json``), on
which no validation location is also driven in training; on the official splits the two overlap in
location. Each file names its ``source``. The AV2 lists are log ids that may lie in any of the root's
three folders (:func:`find_logs`).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from functools import lru_cache
from importlib import resources
from pathlib import Path

__all__ = ["SPLIT_SCHEMES", "check_split_scheme", "find_logs", "split_lists", "split_source"]

#: the split schemes, the data set's own first
SPLIT_SCHEMES: tuple[str, ...] = ("official", "disjoint")
#: (format, scheme) -> the list file in ``safemap_geo/data/resources/``
_LIST_FILES: dict[tuple[str, str], str] = {
    ("nuscenes", "official"): "nuscenes_splits.json",
    ("nuscenes", "disjoint"): "nuscenes_splits_disjoint.json",
    ("av2", "disjoint"): "av2_splits_disjoint.json",
}


def check_split_scheme(scheme: str) -> str:
    """``scheme`` if it is one of :data:`SPLIT_SCHEMES`; else a ValueError listing them."""
    if scheme not in SPLIT_SCHEMES:
        raise ValueError(f"unknown split_scheme {scheme!r}; valid schemes are {list(SPLIT_SCHEMES)}")
    return scheme


@lru_cache(maxsize=8)
def _list_file(fmt: str, scheme: str) -> dict:
    name = _LIST_FILES.get((fmt, check_split_scheme(scheme)))
    if name is None:
        raise ValueError(f"{fmt}: the {scheme!r} splits are not lists (they are the root's folders)")
    return json.loads(resources.files("safemap_geo.data").joinpath(f"resources/{name}").read_text())


def split_lists(fmt: str, scheme: str) -> dict[str, tuple[str, ...]]:
    """The scene names (``fmt="nuscenes"``) or log ids (``"av2"``, ``disjoint`` only) of each split of
    ``scheme``: ``{split: names}``."""
    return {k: tuple(v) for k, v in _list_file(fmt, scheme).items() if isinstance(v, list)}


def split_source(fmt: str, scheme: str) -> str:
    """Where the lists of ``scheme`` come from (the file's ``source``)."""
    return str(_list_file(fmt, scheme)["source"])


def find_logs(root: Path, ids: Sequence[str], folders: Sequence[str]) -> tuple[list[Path], list[str]]:
    """``(log folders found, ids found in none)``: each id looked up as ``<root>/<folder>/<id>/`` in the
    order of ``folders`` (the first match wins); the found folders keep the order of ``ids``."""
    found, missing = [], []
    for log_id in ids:
        hit = next((root / f / log_id for f in folders if (root / f / log_id).is_dir()), None)
        if hit is None:
            missing.append(log_id)
        else:
            found.append(hit)
    return found, missing
