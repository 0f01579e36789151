"""Atomic file writes (a reader never sees a half-written file) and the one safe way to read a torch file.

Every writer goes to a temporary file in the destination's directory (same file system), flushes and
``fsync``s it, then ``os.replace``s it over the destination, which POSIX guarantees to be atomic. On any
error the temporary file is removed and the destination is left as it was.

:func:`load_torch_file` is how the project reads every ``.ckpt`` / ``.pt`` file: ``torch.load`` with
``weights_only=True``, so a file from someone else can hold tensors and plain containers but can never run
code while it is read (SECURITY.md).
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

__all__ = [
    "UnsafeFileError",
    "DirectoryLock",
    "append_json_record",
    "atomic_open",
    "atomic_replace",
    "atomic_save_torch",
    "atomic_write_bytes",
    "atomic_write_json",
    "atomic_write_text",
    "load_torch_file",
    "check_writable_dir",
]


@contextlib.contextmanager
def atomic_open(
    path: str | os.PathLike, mode: str = "w", encoding: str | None = "utf-8"
) -> Iterator[IO[Any]]:
    """Open a temporary file that replaces ``path`` when the ``with`` block exits without error.

    Args:
        path: destination; its parent directories are created.
        mode: ``"w"`` (text) or ``"wb"`` (binary).
        encoding: text encoding (ignored in binary mode).
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_open: mode must be 'w' or 'wb', got {mode!r}")
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"atomic_open: {path} is a directory")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, _file_mode(path))  # mkstemp's 0600 would make every report private to its writer
        with os.fdopen(fd, mode, encoding=None if "b" in mode else encoding) as f:
            yield f
        atomic_replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def atomic_replace(tmp: str | os.PathLike, path: str | os.PathLike) -> Path:
    """Commit a finished temporary file: ``fsync`` it, ``os.replace`` it over ``path``, persist the rename.

    The one commit step of every writer here; for a writer that can only write to a path of its own (a
    Lightning checkpoint), write to a temporary name in ``path``'s directory and call this.
    """
    with open(tmp, "rb+") as f:
        os.fsync(f.fileno())
    os.replace(tmp, path)
    _fsync_dir(Path(path).parent)
    return Path(path)


def _fsync_dir(directory: Path) -> None:
    """Persist the rename itself (best effort: not every file system supports fsync on a directory)."""
    with contextlib.suppress(OSError):
        fd = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _file_mode(path: Path) -> int:
    """The permission bits a replaced file keeps (its own), or those a new file would get (0666 & ~umask)."""
    try:
        return path.stat().st_mode & 0o7777
    except FileNotFoundError:
        mask = os.umask(0)  # reading the umask means setting it; put it straight back
        os.umask(mask)
        return 0o666 & ~mask


def atomic_write_text(path: str | os.PathLike, text: str, encoding: str = "utf-8") -> Path:
    """Write ``text`` to ``path`` atomically; returns the path."""
    with atomic_open(path, "w", encoding=encoding) as f:
        f.write(text)
    return Path(path)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically; returns the path."""
    with atomic_open(path, "wb") as f:
        f.write(data)
    return Path(path)


def atomic_write_json(path: str | os.PathLike, obj: Any, indent: int | None = 2) -> Path:
    """Serialise ``obj`` as JSON (NaN/inf rejected: they are not JSON) and write it atomically."""
    try:
        text = json.dumps(obj, indent=indent, allow_nan=False, sort_keys=False)
    except ValueError as e:
        raise ValueError(
            f"atomic_write_json: {path}: object holds NaN or inf, which JSON cannot encode ({e})"
        ) from e
    return atomic_write_text(path, text + "\n")


def append_json_record(path: str | os.PathLike, entry: dict[str, Any]) -> list[dict[str, Any]]:
    """Append ``entry`` to the JSON list of objects at ``path`` (a new list when there is no file) and write
    the list atomically; returns the entries that were there before.

    A file that is not such a list (cut short, edited, another format) is set aside as
    ``<path>.unreadable`` and a new list begins, so a record is never lost to a bad file and never blocks the
    run that appends to it. Appends from several processes are serialised by a waiting :class:`DirectoryLock`
    on ``<path>.lock`` (released by the operating system when a holder dies), so none is lost.
    """
    path = Path(path)
    with DirectoryLock(path.parent, name=f"{path.name}.lock", what="ledger", wait=True):
        return _append_json_record(path, entry)


def _append_json_record(path: Path, entry: dict[str, Any]) -> list[dict[str, Any]]:
    before: list[dict[str, Any]] = []
    if path.is_file():
        try:
            with open(path, encoding="utf-8") as fh:
                before = json.load(fh)
            if not isinstance(before, list) or not all(isinstance(e, dict) for e in before):
                raise ValueError("not a list of objects")
        except ValueError:  # json.JSONDecodeError and UnicodeDecodeError are ValueErrors
            atomic_replace(path, f"{path}.unreadable")
            before = []
    atomic_write_json(path, [*before, entry])
    return before


def atomic_save_torch(obj: Any, path: str | os.PathLike) -> Path:
    """``torch.save(obj)`` to ``path`` atomically; returns the path."""
    import torch

    with atomic_open(path, "wb") as f:
        torch.save(obj, f)
    return Path(path)


class UnsafeFileError(ValueError):
    """A file someone else may have written asks for something the project never does for data (run code)."""


def _weights_only_reason(message: str) -> str:
    """The line of torch's weights-only error that names what the file asked for (not torch's advice)."""
    lines = [ln.strip() for ln in message.splitlines() if ln.strip()]
    useful = [ln for ln in lines[1:] if not ln.startswith("Check the documentation")]
    return " ".join(useful) if useful else message.strip()


def load_torch_file(path: str | os.PathLike, label: str = "ckpt_path") -> Any:
    """``torch.load(path, map_location="cpu", weights_only=True)`` with errors that name the file.

    Only tensors and plain Python containers / numbers / strings load; a pickled object of any other kind
    (a class instance, a function reference such as ``os.system``) is refused before anything is called.
    The project's own checkpoints (Lightning's, with the run config as plain containers) need nothing more.

    Args:
        path: the file.
        label: the config key the path came from, used in the messages (``ckpt_path``, ``init_from``).

    Raises:
        UnsafeFileError: the file holds pickled objects that are not plain data.
        ValueError: the file is missing or not a readable torch file.
    """
    import pickle

    import torch

    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{label}={path}: no such checkpoint file")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as e:
        if "Weights only load failed" in str(e) and "GLOBAL" in str(e):  # a reference to a callable / class
            raise UnsafeFileError(
                f"{label}={path}: refused: the file holds pickled Python objects that are not plain data "
                f"({_weights_only_reason(str(e))}); checkpoints are read with torch.load(weights_only=True), "
                "see SECURITY.md"
            ) from None
        reason = (
            str(e).split("WeightsUnpickler error:")[-1].strip().splitlines()[0] if str(e).strip() else "empty"
        )
        raise ValueError(f"{label}={path}: not a readable checkpoint (UnpicklingError: {reason})") from None
    except Exception as e:  # noqa: BLE001 - a truncated zip, garbage bytes: a corrupt file
        raise ValueError(f"{label}={path}: not a readable checkpoint ({type(e).__name__}: {e})") from None


def check_writable_dir(
    directory: str | os.PathLike, min_free_bytes: int = 0, what: str = "output directory"
) -> Path:
    """Create ``directory`` if needed and check that files can be written there (before long work starts).

    Writes and removes a probe file through :func:`atomic_write_bytes` and checks the free space.

    Raises:
        ValueError: naming the directory and the reason (not creatable, not writable, less than
            ``min_free_bytes`` free).
    """
    directory = Path(directory)
    try:
        directory.mkdir(parents=True, exist_ok=True)
        probe = atomic_write_bytes(directory / f".write_probe.{os.getpid()}", b"ok")
        probe.unlink()
    except OSError as e:
        raise ValueError(f"{what} {directory} is not writable ({e.strerror or e})") from None
    free = shutil.disk_usage(directory).free
    if free < int(min_free_bytes):
        raise ValueError(
            f"{what} {directory}: only {free / 2**20:.1f} MiB free, need at least "
            f"{int(min_free_bytes) / 2**20:.1f} MiB"
        )
    return directory


class DirectoryLock:
    """An exclusive lock on a directory (``fcntl.flock`` on ``<directory>/<name>``); non-blocking, or with
    ``wait`` blocking until the holder releases it.

    The lock belongs to the open file: the operating system releases it when the process ends, also on
    SIGKILL, so a stale lock file never blocks a later run. The file records the holder's PID for messages.

    Raises (on :meth:`acquire`):
        ValueError: another process holds the lock (its PID in the message).
    """

    def __init__(
        self,
        directory: str | os.PathLike,
        name: str = ".lock",
        what: str = "run directory",
        wait: bool = False,
    ) -> None:
        self.path = Path(directory) / name
        self.what, self.wait = what, wait
        self._fd: int | None = None

    def acquire(self) -> DirectoryLock:
        import fcntl

        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX if self.wait else fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            raise ValueError(
                f"{self.what} {self.path.parent} is in use by another process (pid {holder}); "
                "wait for it to finish or choose another directory"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing the descriptor releases the flock
            self._fd = None

    def __enter__(self) -> DirectoryLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()
