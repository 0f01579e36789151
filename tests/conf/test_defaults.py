"""Configs state only what differs from the code: no config file restates a default of the callable it
configures, and every default stays in the composed config (overridable without ``+``)."""

from __future__ import annotations

import dataclasses
import inspect
from pathlib import Path
from typing import Any

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from omegaconf import OmegaConf

from safemap_geo.lit.builders import MODEL_BUILD_KEYS
from safemap_geo.lit.config_defaults import CODE_NODES, callable_defaults, code_node, config_value, locate
from safemap_geo.lit.module import MapLitModule
from safemap_geo.lit.view_masking import ViewMasking
from safemap_geo.models.safemap import dbevc_defaults, gpvr_defaults
from safemap_geo.utils.paths import config_dir

CONF = config_dir()
FILES = sorted(p.relative_to(CONF).as_posix() for p in CONF.rglob("*.yaml"))
#: keys of a config block that are Hydra's or the builders', not arguments of its callable
NOT_ARGUMENTS = {"_target_", "_partial_", "_recursive_", "_convert_", "defaults"}
#: blocks without a ``_target_`` that a builder passes to a known callable: (file, key) -> callable
BUILT_BLOCKS = {("train.yaml", "module"): MapLitModule}
#: files whose package is a nested option block: file -> its defaults
OPTION_FILES = {"masking/one_view.yaml": dataclasses.asdict(ViewMasking())}


def _raw(rel: str) -> dict[str, Any]:
    node = OmegaConf.to_container(OmegaConf.load(CONF / rel), resolve=False)
    return node if isinstance(node, dict) else {}


def _package_target(value: Any) -> Any:
    if isinstance(value, str) and value.startswith("safemap_geo."):
        return locate(value)
    return None


def _file_target(rel: str) -> Any:
    """The callable a group file configures: its ``_target_``, or that of the same-group file it extends."""
    node = _raw(rel)
    if "_target_" in node:
        return _package_target(node["_target_"])
    group = Path(rel).parent
    for entry in node.get("defaults", []):
        if isinstance(entry, str) and (CONF / group / f"{entry}.yaml").is_file():
            return _file_target((group / f"{entry}.yaml").as_posix())
    return None


def _same(a: Any, b: Any) -> bool:
    """Equal as config values (True is not 1; lists elementwise)."""
    if isinstance(a, bool) or isinstance(b, bool):
        return isinstance(a, bool) and isinstance(b, bool) and a == b
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return type(a) is not list and type(b) is not list and a == b


def _restated(block: dict, defaults: dict, where: str) -> list[str]:
    """``where.key = value`` for each literal value of ``block`` equal to its default (nested option blocks
    checked against their own defaults); interpolations are links, not values."""
    out = []
    for key, value in block.items():
        if key in NOT_ARGUMENTS or key not in defaults:
            continue
        default = config_value(defaults[key])
        if isinstance(value, dict) and isinstance(default, dict):
            out += _restated(value, default, f"{where}.{key}")
        elif not (isinstance(value, str) and "${" in value) and _same(value, default):
            out.append(f"{where}.{key} = {value!r}")
    return out


def _blocks(node: Any, where: str):
    """Every mapping of a raw config with a ``_target_`` of the package: (location, mapping, callable)."""
    if isinstance(node, dict):
        fn = _package_target(node.get("_target_"))
        if fn is not None:
            yield where, node, fn
        for key, value in node.items():
            yield from _blocks(value, f"{where}.{key}" if where else str(key))
    elif isinstance(node, list):
        for i, value in enumerate(node):
            yield from _blocks(value, f"{where}[{i}]")


def _checked(rel: str):
    node = _raw(rel)
    found = list(_blocks(node, ""))
    if "_target_" not in node and (fn := _file_target(rel)) is not None:
        found.append(("", node, fn))  # a group file that extends another one of its group
    for (file, key), fn in BUILT_BLOCKS.items():
        if file == rel and isinstance(node.get(key), dict):
            found.append((key, node[key], fn))
    return found


@pytest.mark.parametrize("rel", FILES)
def test_no_config_restates_a_code_default(rel):
    node = _raw(rel)
    restated = []
    for where, block, fn in _checked(rel):
        restated += _restated(block, callable_defaults(fn), f"{rel}:{where}")
    if rel in OPTION_FILES:
        restated += _restated(node, OPTION_FILES[rel], f"{rel}:")
    assert not restated, "restates the code's default (drop it): " + "; ".join(restated)


@pytest.mark.parametrize("rel", FILES)
def test_config_keys_are_arguments(rel):
    """A key that is no argument of its callable is a typo or a stale option (the builder keys aside)."""
    unknown = []
    for where, block, fn in _checked(rel):
        if _takes_any_keyword(fn):
            continue
        known = set(callable_defaults(fn)) | set(_required(fn)) | NOT_ARGUMENTS
        if "SafeMap" in getattr(fn, "__name__", "") or "MapTRLite" in getattr(fn, "__name__", ""):
            known |= set(MODEL_BUILD_KEYS)
        unknown += [f"{rel}:{where}.{k}" for k in block if k not in known]
    assert not unknown, f"not arguments of their callable: {unknown}"


def _required(fn: Any) -> list[str]:
    init = fn.__init__ if isinstance(fn, type) else fn
    return [p.name for p in inspect.signature(init).parameters.values() if p.default is p.empty]


def _takes_any_keyword(fn: Any) -> bool:
    """Whether ``fn`` passes unknown keywords on beyond the package (``**kwargs`` at the end of its chain, or
    an ``__init__`` of another library)."""
    chain = [c for c in inspect.getmro(fn) if "__init__" in vars(c)] if isinstance(fn, type) else [fn]
    for f in chain:
        if isinstance(f, type) and not f.__module__.startswith("safemap_geo"):
            return True
        init = vars(f)["__init__"] if isinstance(f, type) else f
        if not any(p.kind is p.VAR_KEYWORD for p in inspect.signature(init).parameters.values()):
            return False
    return True


def test_the_checks_catch_a_restated_value():
    """The rule itself can fail: a block restating a default is reported, a changed or linked one is not."""
    defaults = {
        "num_vec": 50,
        "heights": (-0.5, 0.0),
        "gpvr": {"sigma": 3.0, "enabled": True},
        "bev_seg": False,
    }
    block = {"num_vec": 50, "heights": [-0.5, 0.0], "gpvr": {"sigma": 3, "enabled": False}, "bev_seg": 0}
    got = _restated(block, defaults, "m")
    assert got == ["m.num_vec = 50", "m.heights = [-0.5, 0.0]", "m.gpvr.sigma = 3"]
    assert _restated({"num_vec": "${x}", "bev_seg": True}, defaults, "m") == []


def _compose(overrides):
    GlobalHydra.instance().clear()
    with initialize_config_dir(str(CONF), version_base="1.3"):
        return OmegaConf.to_container(compose("train", overrides=list(overrides)), resolve=False)


def _missing_defaults(node: Any, where: str = "") -> list[str]:
    out = []
    if isinstance(node, dict):
        fn = _package_target(node.get("_target_"))
        if where == "module":
            fn = MapLitModule
        if fn is not None:
            out += [f"{where}.{k}" for k in callable_defaults(fn) if k not in node and k not in _skips(fn)]
        for key, value in node.items():
            out += _missing_defaults(value, f"{where}.{key}" if where else str(key))
    return out


def _skips(fn: Any) -> tuple[str, ...]:
    for path, skip in CODE_NODES.values():
        if locate(path) is fn:
            return skip
    return ()


@pytest.mark.parametrize(
    "overrides",
    [
        [],
        ["model=safemap"],
        ["model=safemap_ray"],
        ["model=masking_only"],
        ["data=nuscenes", "data.root=/data"],
        ["data=av2", "data.root=/data"],
        ["experiment=demo"],
        ["experiment=robust_safemap_tuned", "protocol=finetune_long"],
    ],
)
def test_every_code_default_stays_overridable(overrides):
    """The composed config holds every argument of every package callable, from the code's nodes."""
    cfg = _compose(overrides)
    assert _missing_defaults(cfg) == []
    assert cfg["module"]["view_masking"].keys() == dataclasses.asdict(ViewMasking()).keys()


def test_code_nodes_are_the_signatures():
    assert code_node("bev_grid") == {"x_range": [-30.0, 30.0], "y_range": [-15.0, 15.0], "resolution": 1.2}
    assert code_node("lit_module")["backbone_lr_mult"] == 1.0
    assert code_node("synthroad")["image_size"] == [128, 352]
    safemap = code_node("safemap")
    assert safemap["gpvr"] == config_value(gpvr_defaults()) and safemap["dbevc"] == config_value(
        dbevc_defaults()
    )
    with pytest.raises(ValueError, match="unknown code node"):
        code_node("nope")


def test_gpvr_and_dbevc_options_derive_from_the_signatures():
    assert set(gpvr_defaults()) == {
        "enabled", "rec_weight", "lift", "temporal", "refine_sampling", "depth_range", "sampler",
        "num_points", "num_heads", "num_blocks", "mlp_ratio", "sigma", "sigma_deg", "resample", "dropout",
        "seed",
    }  # fmt: skip
    assert gpvr_defaults()["enabled"] is True and gpvr_defaults()["rec_weight"] == 0.05
    assert gpvr_defaults()["lift"] == "mean"
    assert dbevc_defaults() == {"enabled": True, "distance": "mse", "weight": 5.0, "tau": 1.0}
