"""What may be built from a file someone else wrote: an explicit registry of ``_target_`` strings.

A checkpoint's saved run config is data. ``safemap-eval`` rebuilds the network, the rig, the BEV grid and
the data module from it, so before anything is instantiated :func:`vet_run_config` checks every
``_target_`` in those sections (nested ones included, e.g. the model's ``rig``) against
:data:`TRUSTED_TARGETS`. The check compares strings and imports nothing: importing a module named by a
file would already run that module's code. Anything else is refused with :class:`UntrustedConfigError`,
naming the target and the file; nothing is called.

Resuming (``safemap-train ckpt_path=...``) restores Lightning's ``ModelCheckpoint`` state, whose paths
Lightning may later delete (the checkpoint that drops out of the top-k) or report; :func:`vet_resume_state`
refuses a checkpoint whose saved paths leave the checkpoint folder it names.

Arguments that are file-system paths (a model's ``init_from``, ``SynthRoadDataModule.cache_dir``) are data
too: they are dropped from the saved config, so they take the class default (none) unless the user's own
config or command line gives them again. A new model or data-module class that ``safemap-eval`` should
rebuild from a checkpoint is added to :data:`TRUSTED_TARGETS` (a user's own classes: ``trusted_models``).
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

from safemap_geo.utils.io import UnsafeFileError

__all__ = [
    "MOVED_TARGETS",
    "NESTED_KINDS",
    "RUN_CONFIG_SECTIONS",
    "TRUSTED_TARGETS",
    "TrustedTarget",
    "UntrustedConfigError",
    "vet_resume_state",
    "vet_run_config",
    "vet_section",
]


class UntrustedConfigError(UnsafeFileError):
    """A saved config asks to build something outside the registry (or uses Hydra features data must not)."""


@dataclass(frozen=True)
class TrustedTarget:
    """One registry entry.

    Args:
        kind: ``model``, ``rig``, ``grid`` or ``data``: where the target may be built.
        path_args: arguments that are file-system paths; never taken from a saved config.
    """

    kind: str
    path_args: tuple[str, ...] = ()


#: every model: ``init_from`` (the baseline a fine-tune starts from, read by lit.builders.build_model)
_MODEL = TrustedTarget("model", path_args=("init_from",))
_SYNTHROAD = TrustedTarget("data", path_args=("cache_dir",))
_REAL_DATA = TrustedTarget("data", path_args=("root", "cache_dir"))

#: ``_target_`` -> entry: the project's model classes, the rig and grid factories and the data modules,
#: each under the names the shipped configs use and the defining module's name.
TRUSTED_TARGETS: Mapping[str, TrustedTarget] = MappingProxyType(
    {
        "safemap_geo.models.MapTRLite": _MODEL,
        "safemap_geo.models.maptr.MapTRLite": _MODEL,
        "safemap_geo.models.safemap.SafeMap": _MODEL,
        "safemap_geo.lit.factories.camera_rig": TrustedTarget("rig"),
        "safemap_geo.lit.factories.bev_grid": TrustedTarget("grid"),
        "safemap_geo.data.SynthRoadDataModule": _SYNTHROAD,
        "safemap_geo.data.synthroad.datamodule.SynthRoadDataModule": _SYNTHROAD,
        "safemap_geo.data.real.nuscenes.NuScenesDataModule": _REAL_DATA,
        "safemap_geo.data.real.argoverse2.Argoverse2DataModule": _REAL_DATA,
    }
)

#: ``_target_`` strings of earlier releases -> the same class under its current path: a checkpoint saved
#: before a class moved keeps loading (the saved string is rewritten before it is checked)
MOVED_TARGETS: Mapping[str, str] = MappingProxyType(
    {
        f"{old}.{name}": f"{new}.{name}"
        for old, new, name in (
            ("safemap_geo.data.datamodule", "safemap_geo.data.synthroad.datamodule", "SynthRoadDataModule"),
            ("safemap_geo.data.nuscenes", "safemap_geo.data.real.nuscenes", "NuScenesDataModule"),
            ("safemap_geo.data.argoverse2", "safemap_geo.data.real.argoverse2", "Argoverse2DataModule"),
        )
    }
)

#: kinds that may be nested inside a target of each kind (a model's and a data module's rig and grid).
NESTED_KINDS: Mapping[str, tuple[str, ...]] = MappingProxyType(
    {
        "model": ("rig", "grid"),
        "data": ("rig", "grid"),
        "rig": (),
        "grid": (),
    }
)

#: the run-config sections ``safemap-eval`` builds, each with the kind its top-level target must be.
RUN_CONFIG_SECTIONS: Mapping[str, str] = MappingProxyType(
    {"model": "model", "rig": "rig", "grid": "grid", "data": "data"}
)


def _registry(trusted_models: Iterable[str]) -> dict[str, TrustedTarget]:
    registry = dict(TRUSTED_TARGETS)
    for target in trusted_models:
        if not isinstance(target, str) or not target.strip():
            raise ValueError(f"trusted_models: entries must be dotted class paths, got {target!r}")
        registry.setdefault(target, _MODEL)
    return registry


def _current_targets(value: Any) -> Any:
    """``value`` with every ``_target_`` of :data:`MOVED_TARGETS` replaced by the class's current path."""
    if isinstance(value, Mapping):
        out = {k: _current_targets(v) for k, v in value.items()}
        target = out.get("_target_")
        if isinstance(target, str) and target in MOVED_TARGETS:
            out["_target_"] = MOVED_TARGETS[target]
        return out
    if isinstance(value, list | tuple):
        return type(value)(_current_targets(v) for v in value)
    return value


def _refuse(source: str, where: str, what: str) -> UntrustedConfigError:
    return UntrustedConfigError(
        f"{source}: refused to build {where}: {what}; nothing was called (SECURITY.md)"
    )


def _vet_value(
    value: Any, kinds: tuple[str, ...], source: str, where: str, registry: Mapping[str, TrustedTarget]
) -> None:
    if isinstance(value, Mapping):
        if "_target_" in value:
            _vet_node(value, kinds, source, where, registry)
            return
        for key, item in value.items():
            _vet_value(item, kinds, source, f"{where}.{key}", registry)
    elif isinstance(value, list | tuple):
        for i, item in enumerate(value):
            _vet_value(item, kinds, source, f"{where}[{i}]", registry)
    elif isinstance(value, str) and "${" in value:
        raise _refuse(
            source, where, f"the saved value {value!r} is an interpolation (a saved config is resolved)"
        )


def _vet_data(value: Any, source: str, where: str) -> None:
    """A saved value that is never instantiated: only interpolations (``${oc.env:...}``) are refused."""
    if isinstance(value, Mapping):
        for key, item in value.items():
            _vet_data(item, source, f"{where}.{key}")
    elif isinstance(value, list | tuple):
        for i, item in enumerate(value):
            _vet_data(item, source, f"{where}[{i}]")
    elif isinstance(value, str) and "${" in value:
        raise _refuse(
            source, where, f"the saved value {value!r} is an interpolation (a saved config is resolved)"
        )


def _vet_node(
    node: Any, kinds: tuple[str, ...], source: str, where: str, registry: Mapping[str, TrustedTarget]
) -> TrustedTarget:
    if not isinstance(node, Mapping):
        raise _refuse(source, where, f"expected a config with a _target_, got {type(node).__name__}")
    target = node.get("_target_")
    entry = registry.get(target) if isinstance(target, str) else None
    if entry is None or entry.kind not in kinds:
        allowed = sorted(name for name, e in registry.items() if e.kind in kinds)
        kind_words = " / ".join(kinds) if kinds else "no nested"
        raise _refuse(
            source,
            where,
            f"`_target_: {target}` is not one of the project's {kind_words} targets "
            f"({', '.join(allowed) or 'none may be nested here'})",
        )
    for key in node:
        if isinstance(key, str) and key.startswith("_") and key.endswith("_") and key != "_target_":
            raise _refuse(source, f"{where}.{key}", f"Hydra's {key} is not accepted in a saved config")
    for key, value in node.items():
        if key != "_target_":
            _vet_value(value, NESTED_KINDS.get(entry.kind, ()), source, f"{where}.{key}", registry)
    return entry


def vet_section(
    node: Any, kind: str, source: str, where: str | None = None, trusted_models: Iterable[str] = ()
) -> tuple[dict[str, Any], list[str]]:
    """Check one saved config section before it is instantiated; drop its path arguments.

    Args:
        node: the section as plain containers (``{"_target_": ..., ...}``).
        kind: what its top-level target must be (``model``, ``rig``, ``grid``, ``data``).
        source: the file it came from (named in the errors).
        where: the section's name in the errors (default ``kind``).
        trusted_models: more model targets the user's own config trusts (``trusted_models``).

    Returns:
        ``(section without its path arguments, names of the dropped arguments)``; targets of
        :data:`MOVED_TARGETS` come back under their current paths.

    Raises:
        UntrustedConfigError: a target (top-level or nested) outside the registry or of the wrong kind, a
            Hydra special key other than ``_target_`` (``_args_``, ``_partial_``, ...), or an interpolation.
    """
    registry = _registry(trusted_models)
    node = _current_targets(node)
    entry = _vet_node(node, (kind,), str(source), where or kind, registry)
    dropped = [k for k in entry.path_args if k in node]
    return {k: v for k, v in node.items() if k not in entry.path_args}, dropped


def vet_run_config(
    run_cfg: Any,
    source: str,
    sections: Mapping[str, str] = RUN_CONFIG_SECTIONS,
    trusted_models: Iterable[str] = (),
) -> tuple[dict[str, Any], list[str]]:
    """Check a checkpoint's saved run config: the sections in ``sections`` fully, interpolations everywhere.

    Sections not in ``sections`` (``optimizer``, ``trainer``, ``callbacks``, ...) are never instantiated
    from a checkpoint; they are kept as data.

    Args:
        run_cfg: the saved run config (plain containers).
        source: the checkpoint file (named in the errors).
        sections: ``{section: kind}`` of the sections that will be instantiated; each must be present.
        trusted_models: more model targets the user's own config trusts.

    Returns:
        ``(run config with the sections vetted and their path arguments dropped, ["model.init_from", ...])``.

    Raises:
        ValueError: not a mapping, or a section missing.
        UntrustedConfigError: see :func:`vet_section`; also an interpolation anywhere in the config.
    """
    if not isinstance(run_cfg, Mapping):
        raise ValueError(f"{source}: the saved run config is not a mapping (not written by safemap-train)")
    out: dict[str, Any] = {}
    dropped: list[str] = []
    for key, value in run_cfg.items():
        if key in sections:
            out[key], gone = vet_section(
                value, sections[key], source, where=key, trusted_models=trusted_models
            )
            dropped += [f"{key}.{name}" for name in gone]
        else:  # never instantiated (optimizer, trainer, ...): read as data only
            _vet_data(value, str(source), str(key))
            out[key] = value
    missing = [key for key in sections if key not in run_cfg]
    if missing:
        raise ValueError(f"{source}: the saved run config has no {', '.join(missing)} section")
    return out, dropped


_CHECKPOINT_PATH_KEYS = ("best_model_path", "kth_best_model_path", "last_model_path")


def _inside(path: str, folder: str) -> bool:
    """``path`` lies in ``folder`` after normalising ``..`` (lexically, as Lightning compares them)."""
    if "://" in path or "://" in folder:
        return False
    p, f = os.path.normpath(os.path.abspath(path)), os.path.normpath(os.path.abspath(folder))
    return os.path.commonpath([p, f]) == f and p != f


def vet_resume_state(ckpt: Mapping[str, Any], source: str) -> None:
    """Refuse to resume a checkpoint whose ``ModelCheckpoint`` state names files outside its own folder.

    Lightning restores ``best_k_models``, ``kth_best_model_path``, ``last_model_path`` and
    ``best_model_path`` and may delete the first two later, trusting they lie in ``dirpath``; every such path
    must lie inside the saved ``dirpath`` once ``..`` is normalised, on the local file system.

    Raises:
        UntrustedConfigError: naming the callback, the key and the path.
    """
    states = ckpt.get("callbacks")
    if not isinstance(states, Mapping):
        return
    for name, state in states.items():
        if not isinstance(state, Mapping) or "dirpath" not in state:
            continue
        dirpath = state.get("dirpath")
        paths = [(key, state.get(key)) for key in _CHECKPOINT_PATH_KEYS]
        best_k = state.get("best_k_models")
        paths += [("best_k_models", key) for key in (best_k if isinstance(best_k, Mapping) else {})]
        for key, path in paths:
            if path in (None, ""):
                continue
            if not isinstance(path, str) or not isinstance(dirpath, str) or not _inside(path, dirpath):
                raise UntrustedConfigError(
                    f"{source}: refused to resume: callback state {name!r} {key} = {path!r} lies outside its "
                    f"checkpoint folder {dirpath!r}; nothing was called (SECURITY.md)"
                )
