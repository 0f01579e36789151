"""How every command reports a user error: one line ``error: ...`` on stderr and exit status 2.

A ``ValueError`` (the project's bad-input error: bad config values, missing or corrupt files) ends the
command with that line and no traceback; ``HYDRA_FULL_ERROR=1`` re-raises it with its traceback. Hydra's
``instantiate`` wraps errors of the objects it builds; the ``ValueError`` inside is what is printed.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator

__all__ = ["EXIT_USER_ERROR", "user_error_message", "user_errors"]

EXIT_USER_ERROR = 2


def user_error_message(exc: BaseException) -> str | None:
    """The message of the ``ValueError`` that ``exc`` is or wraps (its ``raise ... from`` chain), else
    None."""
    seen: set[int] = set()
    e: BaseException | None = exc
    while e is not None and id(e) not in seen:
        seen.add(id(e))
        if isinstance(e, ValueError):
            return " ".join(str(e).split()) or type(e).__name__
        e = e.__cause__
    return None


@contextlib.contextmanager
def user_errors(prog: str | None = None) -> Iterator[None]:
    """Turn a ``ValueError`` raised in the block into ``error: <message>`` on stderr and ``SystemExit(2)``."""
    try:
        yield
    except Exception as exc:
        message = user_error_message(exc)
        if message is None or os.environ.get("HYDRA_FULL_ERROR") == "1":
            raise
        print(f"{prog + ': ' if prog else ''}error: {message}", file=sys.stderr, flush=True)
        raise SystemExit(EXIT_USER_ERROR) from None
