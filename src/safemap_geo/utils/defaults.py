"""The defaults of a callable's keyword arguments, read from its signature: the one home of every default a
config may leave out."""

from __future__ import annotations

import inspect
from collections.abc import Callable
from typing import Any

__all__ = ["signature_defaults"]

_PACKAGE = "safemap_geo"


def _own_defaults(fn: Callable) -> tuple[dict[str, Any], bool]:
    """``({name: default}, takes **kwargs)`` of one function's signature."""
    params = inspect.signature(fn).parameters.values()
    defaults = {
        p.name: p.default
        for p in params
        if p.default is not p.empty and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)
    }
    return defaults, any(p.kind is p.VAR_KEYWORD for p in params)


def signature_defaults(fn: Callable) -> dict[str, Any]:
    """``{name: default}`` of the arguments of ``fn`` that have a default.

    For a class, its ``__init__``; when that takes ``**kwargs``, the ``__init__`` of the next base class of
    the package that defines one (what the keywords are passed on to), and so on; a subclass's default wins.
    A function's ``**kwargs`` are not followed.

    Raises:
        ValueError: ``fn`` is not callable.
    """
    if not callable(fn):
        raise ValueError(f"signature_defaults: need a function or a class, got {type(fn).__name__}")
    if not inspect.isclass(fn):
        return _own_defaults(fn)[0]
    out: dict[str, Any] = {}
    for cls in inspect.getmro(fn):
        if "__init__" not in vars(cls) or not cls.__module__.startswith(_PACKAGE):
            continue
        defaults, more = _own_defaults(vars(cls)["__init__"])
        for name, value in defaults.items():
            out.setdefault(name, value)
        if not more:
            break
    return out
