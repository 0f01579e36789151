"""On-disk sample cache: one ``.npz`` per sample, atomic writes, sha256 checksums, self-healing reads.

Each entry holds the rendered images as uint8 (N, H, W, 3), the GT points concatenated with their offsets,
the labels, optionally the per-camera depth targets (N, h_d, w_d) float16, and a sha256 over all of them plus
the entry's key. Writes go through
:func:`safemap_geo.utils.io.atomic_open` (a temporary file in the same folder, then ``os.replace``), so a
reader never sees a half-written entry. A read that fails (bad zip, truncated file, missing array, checksum
mismatch) returns ``None`` after a warning and removes the entry, and the caller renders the sample again.

The cache is bounded: with ``max_bytes`` set, a write that takes the folder over the bound removes the least
recently used entries (reads refresh an entry's modification time) until it holds at most ``LOW_WATER`` of the
bound, so the folder is listed once per tenth of the bound written rather than on every write. Each
process keeps its own running total, so with several writers at once (data-loader workers) the folder may
exceed the bound by about one entry per writer.
"""

from __future__ import annotations

import hashlib
import json
import os
import warnings
import zipfile
from pathlib import Path
from typing import NamedTuple

import numpy as np

from safemap_geo.utils.io import atomic_open

__all__ = ["LOW_WATER", "SampleCache", "CachedSample"]

# share of max_bytes an eviction brings the folder down to
LOW_WATER = 0.9


class CachedSample(NamedTuple):
    """One entry: images (N, H, W, 3) uint8, gt_pts list of (P_k, 2) float32, gt_labels (K,) int64, depth
    (N, h_d, w_d) float16 or None (an entry written without depth)."""

    images: np.ndarray
    gt_pts: list[np.ndarray]
    gt_labels: np.ndarray
    depth: np.ndarray | None


def _digest(key: str, *arrays: np.ndarray) -> str:
    h = hashlib.sha256(key.encode())
    for a in arrays:
        h.update(repr((a.dtype.str, a.shape)).encode())
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


class SampleCache:
    """A folder of cached samples for one dataset configuration.

    Args:
        root: the cache folder (created if missing).
        config: everything that determines the pixels apart from (split, index): seed, image size, rig
            fingerprint, renderer version and options. Different configs never share entries.
        max_bytes: bound on the size of every entry under ``root`` together (all configurations); None:
            unbounded.
    """

    def __init__(self, root: str | os.PathLike, config: dict, max_bytes: int | None = None) -> None:
        if max_bytes is not None and not (isinstance(max_bytes, int | float) and max_bytes > 0):
            raise ValueError(f"SampleCache: max_bytes must be a positive number or None, got {max_bytes!r}")
        self.root = Path(root)
        self.max_bytes = None if max_bytes is None else int(max_bytes)
        self._used: int | None = None  # bytes under root, counted on the first write
        self.config = dict(config)
        try:
            self._config_key = json.dumps(self.config, sort_keys=True)
        except (TypeError, ValueError) as e:
            raise ValueError(f"SampleCache: config must be JSON-serialisable, got {config!r}: {e}") from None
        self.tag = hashlib.sha1(self._config_key.encode()).hexdigest()[:16]

    def key(self, split: str, index: int) -> str:
        """The entry's full key (config, split, index)."""
        return f"{self._config_key}|{split}|{int(index)}"

    def path(self, split: str, index: int) -> Path:
        """File of one entry: ``root/<tag>/<split>-<index>.npz``."""
        return self.root / self.tag / f"{split}-{int(index):07d}.npz"

    def load(self, split: str, index: int) -> CachedSample | None:
        """The cached sample (:class:`CachedSample`) or ``None`` (missing or corrupt; corrupt entries are
        removed)."""
        path = self.path(split, index)
        if not path.exists():
            return None
        try:
            with np.load(path, allow_pickle=False) as z:
                images, pts, offsets, labels = z["images"], z["pts"], z["offsets"], z["labels"]
                depth = z["depth"] if "depth" in z.files else None
                stored = str(z["sha256"])
            extra = () if depth is None else (depth,)
            ok = stored == _digest(self.key(split, index), images, pts, offsets, labels, *extra)
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as e:
            ok, stored = False, f"unreadable ({type(e).__name__}: {e})"
        if not ok:
            warnings.warn(
                f"SampleCache: corrupt entry {path} ({stored[:40]}); it will be rendered again", stacklevel=2
            )
            try:
                path.unlink()
            except OSError:
                pass
            return None
        if self.max_bytes is not None:
            try:
                os.utime(path)  # most recently used
            except OSError:
                pass
        gt = [pts[a:b].copy() for a, b in zip(offsets[:-1], offsets[1:])]
        return CachedSample(images, gt, labels, depth)

    def save(
        self,
        split: str,
        index: int,
        images: np.ndarray,
        gt_pts: list[np.ndarray],
        gt_labels: np.ndarray,
        depth: np.ndarray | None = None,
    ) -> Path:
        """Write one entry atomically (with the depth targets (N, h_d, w_d), stored as float16, when given);
        returns its path."""
        path = self.path(split, index)
        path.parent.mkdir(parents=True, exist_ok=True)
        images = np.ascontiguousarray(images, dtype=np.uint8)
        pts = np.concatenate(gt_pts, axis=0).astype(np.float32) if gt_pts else np.zeros((0, 2), np.float32)
        offsets = np.concatenate([[0], np.cumsum([len(p) for p in gt_pts])]).astype(np.int64)
        labels = np.asarray(gt_labels, dtype=np.int64)
        arrays = {"images": images, "pts": pts, "offsets": offsets, "labels": labels}
        if depth is not None:
            depth = np.ascontiguousarray(depth, dtype=np.float16)
            if depth.ndim != 3 or depth.shape[0] != images.shape[0]:
                raise ValueError(
                    f"SampleCache: depth must be (N, h_d, w_d) with N = {images.shape[0]}, got {depth.shape}"
                )
            arrays["depth"] = depth
        digest = _digest(self.key(split, index), *arrays.values())
        with atomic_open(path, "wb") as f:
            np.savez(f, **arrays, sha256=np.array(digest))
        if self.max_bytes is not None:
            self._account(path)
        return path

    def _entries(self) -> list[tuple[float, int, Path]]:
        out = []
        for p in self.root.glob("*/*.npz"):
            try:
                st = p.stat()
            except OSError:  # removed by another process meanwhile
                continue
            out.append((st.st_mtime, st.st_size, p))
        return out

    def _account(self, written: Path) -> None:
        """Add ``written`` to the running total; over the bound, remove the least recently used entries down
        to ``LOW_WATER`` of it."""
        if self._used is None:
            self._used = sum(size for _, size, _ in self._entries())
        else:
            self._used += written.stat().st_size
        if self._used <= self.max_bytes:
            return
        entries = sorted(self._entries(), key=lambda e: e[0])
        self._used = sum(size for _, size, _ in entries)
        for _, size, p in entries:
            if self._used <= LOW_WATER * self.max_bytes:
                break
            if p == written:
                continue
            try:
                p.unlink()
            except OSError:
                continue
            self._used -= size
