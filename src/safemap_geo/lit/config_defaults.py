"""The code's defaults as Hydra config nodes: the ``code`` group that the configs build on.

A config file states only what differs from the code. It includes the node of its callable first, e.g.
``conf/model/maptr_lite.yaml``::

    defaults:
      - /code/maptr_lite@_here_
      - _self_
    _target_: safemap_geo.models.MapTRLite

so the composed config still holds every argument (``model.num_vec=10`` overrides without ``+``, and
``--cfg job`` prints them all), while each value lives once, in the callable's signature
(:func:`~safemap_geo.utils.defaults.signature_defaults`). SafeMap's ``gpvr`` / ``dbevc`` blocks are the
derived :func:`~safemap_geo.models.safemap.gpvr_defaults` / ``dbevc_defaults``.

The nodes are registered in Hydra's ConfigStore by :func:`register_code_nodes`, which the package's Hydra
plugin (``hydra_plugins.safemap_geo_defaults``) runs whenever Hydra starts.
"""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Callable, Mapping
from typing import Any

from safemap_geo.utils.defaults import signature_defaults

__all__ = ["CODE_GROUP", "CODE_NODES", "code_node", "config_differences", "register_code_nodes"]

#: the config group of the nodes (``/code/<name>`` in a defaults list)
CODE_GROUP = "code"

#: node name -> (the callable whose signature gives it, its arguments that are no config values)
CODE_NODES: dict[str, tuple[str, tuple[str, ...]]] = {
    "maptr_lite": ("safemap_geo.models.maptr.MapTRLite", ()),
    "safemap": ("safemap_geo.models.safemap.SafeMap", ()),
    "synthroad": ("safemap_geo.data.synthroad.datamodule.SynthRoadDataModule", ()),
    "nuscenes": ("safemap_geo.data.real.nuscenes.NuScenesDataModule", ()),
    "argoverse2": ("safemap_geo.data.real.argoverse2.Argoverse2DataModule", ()),
    "camera_rig": ("safemap_geo.lit.factories.camera_rig", ()),
    "bev_grid": ("safemap_geo.lit.factories.bev_grid", ()),
    "map_criterion": ("safemap_geo.models.losses.MapCriterion", ("matcher",)),
    "warmup_cosine": ("safemap_geo.lit.schedules.warmup_cosine", ()),
    "lit_module": ("safemap_geo.lit.module.MapLitModule", ("class_names", "run_config")),
    "step_time_estimate": ("safemap_geo.lit.budget.StepTimeEstimate", ()),
    "step_cost": ("safemap_geo.lit.budget.StepCost", ()),
    "bev_picture_logger": ("safemap_geo.lit.tracking.BevPictureLogger", ()),
    "tensorboard_logger": ("safemap_geo.lit.builders.tensorboard_logger", ()),
}

_PLAIN = (type(None), bool, int, float, str)


def config_value(value: Any) -> Any:
    """``value`` as a config holds it (tuples as lists), or raise ValueError for what a config cannot hold."""
    if isinstance(value, _PLAIN):
        return value
    if isinstance(value, list | tuple):
        return [config_value(v) for v in value]
    if isinstance(value, Mapping):
        return {str(k): config_value(v) for k, v in value.items()}
    raise ValueError(f"a {type(value).__name__} default is no config value")


def locate(path: str) -> Callable:
    """The callable at a dotted path (``package.module.Name``)."""
    module, _, name = path.rpartition(".")
    return getattr(importlib.import_module(module), name)


def callable_defaults(fn: Callable) -> dict[str, Any]:
    """The signature defaults of a config's ``_target_`` (:func:`signature_defaults`), with the nested
    option blocks filled by their own defaults: SafeMap's ``gpvr`` / ``dbevc``
    (:func:`~safemap_geo.models.safemap.gpvr_defaults` / ``dbevc_defaults``) and MapLitModule's
    ``view_masking`` (the fields of :class:`~safemap_geo.lit.view_masking.ViewMasking`)."""
    from safemap_geo.lit.module import MapLitModule
    from safemap_geo.lit.view_masking import ViewMasking
    from safemap_geo.models.safemap import SafeMap, dbevc_defaults, gpvr_defaults

    defaults = signature_defaults(fn)
    if isinstance(fn, type) and issubclass(fn, SafeMap):
        defaults.update(gpvr=gpvr_defaults(), dbevc=dbevc_defaults())
    if isinstance(fn, type) and issubclass(fn, MapLitModule):
        defaults.update(view_masking=dataclasses.asdict(ViewMasking()))
    return defaults


def code_node(name: str) -> dict[str, Any]:
    """The config node ``code/<name>``: every default of its callable (:data:`CODE_NODES`) as config values.

    Raises:
        ValueError: an unknown name, or a default that is no config value (add it to the node's skips).
    """
    if name not in CODE_NODES:
        raise ValueError(f"unknown code node {name!r}; known: {sorted(CODE_NODES)}")
    path, skip = CODE_NODES[name]
    defaults = callable_defaults(locate(path))
    try:
        return {k: config_value(v) for k, v in defaults.items() if k not in skip}
    except ValueError as e:
        raise ValueError(f"code node {name!r} ({path}): {e}") from None


def register_code_nodes(store: Any = None) -> None:
    """Store every :data:`CODE_NODES` entry in Hydra's ConfigStore (or ``store``) under :data:`CODE_GROUP`."""
    if store is None:
        from hydra.core.config_store import ConfigStore

        store = ConfigStore.instance()
    for name in CODE_NODES:
        store.store(group=CODE_GROUP, name=name, node=code_node(name))


def _node_defaults(node: Mapping[str, Any]) -> dict[str, Any] | None:
    """The code defaults of a config node's ``_target_`` (None without one, or when it does not import)."""
    target = node.get("_target_")
    if not isinstance(target, str):
        return None
    try:
        return callable_defaults(locate(target))
    except (ImportError, AttributeError, ValueError):
        return None


def config_differences(
    saved: Mapping[str, Any],
    current: Mapping[str, Any],
    defaults: Mapping[str, Any] | None = None,
    path: str = "",
) -> list[str]:
    """The dotted keys where ``current`` differs from ``saved`` (plain config containers), counting a key that
    ``saved`` lacks as the same when ``current`` holds the code default of its node: an option added to the
    code after a run was saved, at the default that computes what the old code did.

    A node's defaults come from its ``_target_`` (:func:`callable_defaults`), and nested option blocks
    (SafeMap's ``gpvr``) take theirs from the node above. A key that ``current`` lacks is a difference.
    """
    own = _node_defaults(current)
    defaults = own if own is not None else (defaults or {})
    out = []
    for key in sorted(set(saved) | set(current), key=str):
        name = f"{path}{key}"
        if key not in current:
            out.append(name)
        elif key not in saved:
            if key not in defaults or config_value(defaults[key]) != current[key]:
                out.append(name)
        elif isinstance(saved[key], Mapping) and isinstance(current[key], Mapping):
            sub = defaults.get(key) if isinstance(defaults.get(key), Mapping) else None
            out += config_differences(saved[key], current[key], sub, f"{name}.")
        elif saved[key] != current[key]:
            out.append(name)
    return out
