"""Every run config the project composes, resolved, with the code defaults filled in, as one JSON file.

What it composes: ``conf/train.yaml`` with each experiment of ``conf/experiment/``, with each ablation (on
``experiment=demo`` and ``experiment=demo_safemap``) and with the plain group choices; every stage of the
demo (``conf/demo.yaml`` through ``safemap_geo.study.demo.build_stages``) and of every study
(``conf/study/*.yaml`` through ``safemap_geo.study.plan.build_config_study``, also ``--smoke``), each with
``conf/train.yaml`` or ``conf/eval.yaml``.

A key a config leaves out takes its callable's default, so the filled configs compare what each object is
built with: every mapping with a ``_target_`` of the package gets its callable's signature defaults (through
``**kwargs`` into the package's base classes), ``module`` gets :class:`MapLitModule`'s (and ``ViewMasking``'s
in ``view_masking``), and a SafeMap ``gpvr`` / ``dbevc`` block the G-PVR / D-BEVC defaults. The code is the
one on ``PYTHONPATH``, the configs those of ``SAFEMAP_CONFIG_DIR`` (default: the checkout's), so two
revisions compare with::

    PYTHONPATH=<rev>/src SAFEMAP_CONFIG_DIR=<rev>/conf python benchmarks/config_snapshot.py --out rev.json
    python benchmarks/config_snapshot.py --diff base.json rev.json
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

PLAIN = (type(None), bool, int, float, str)
HYDRA_KEYS = ("run", "sweep", "mode", "sweeper", "launcher")


def _plain(value: Any) -> Any:
    """``value`` as JSON data (tuples as lists), or a marker for what a config cannot hold."""
    if isinstance(value, PLAIN):
        return value
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    return f"<{type(value).__name__}>"


def _locate(path: str) -> Callable | None:
    module, _, name = path.rpartition(".")
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError):
        return None


def signature_defaults(fn: Callable) -> dict[str, Any]:
    """``{name: default}`` of ``fn``'s arguments with a default; a class's ``**kwargs`` is followed into the
    ``__init__`` of its base classes that belong to the package."""
    out: dict[str, Any] = {}
    chain = (
        [c for c in inspect.getmro(fn) if c.__module__.startswith("safemap_geo")]
        if inspect.isclass(fn)
        else []
    )
    for f in [c.__init__ for c in chain] or [fn]:
        params = inspect.signature(f).parameters.values()
        for p in params:
            if p.default is not p.empty and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
                out.setdefault(p.name, _plain(p.default))
        if not any(p.kind is p.VAR_KEYWORD for p in params):
            break
    return out


def _gpvr_dbevc() -> tuple[dict, dict]:
    safemap = importlib.import_module("safemap_geo.models.safemap")
    if hasattr(safemap, "gpvr_defaults"):
        return _plain(safemap.gpvr_defaults()), _plain(safemap.dbevc_defaults())
    from safemap_geo.models.dbevc import DBEVC
    from safemap_geo.models.gpvr import GPVR
    from safemap_geo.models.gpvr_variants import build_gpvr

    gpvr = {"enabled": True, "rec_weight": 0.05, **signature_defaults(build_gpvr), **signature_defaults(GPVR)}
    return gpvr, {"enabled": True, **signature_defaults(DBEVC)}


def fill_defaults(node: Any, path: str = "") -> Any:
    """``node`` with every omitted argument of its package callables filled in (module docstring)."""
    if isinstance(node, list):
        return [fill_defaults(v, f"{path}[{i}]") for i, v in enumerate(node)]
    if not isinstance(node, dict):
        return node
    out = {k: fill_defaults(v, f"{path}.{k}".lstrip(".")) for k, v in node.items()}
    target = out.get("_target_")
    fn = _locate(target) if isinstance(target, str) and target.startswith("safemap_geo.") else None
    if path == "module":
        import dataclasses

        from safemap_geo.lit.module import MapLitModule
        from safemap_geo.lit.view_masking import ViewMasking

        fn = MapLitModule
        out["view_masking"] = {**dataclasses.asdict(ViewMasking()), **(out.get("view_masking") or {})}
    if fn is not None:
        defaults = signature_defaults(fn)
        defaults.pop("run_config", None)
        defaults.pop("class_names", None)
        out = {**defaults, **out}
        if target and target.endswith("SafeMap"):
            gpvr, dbevc = _gpvr_dbevc()
            out["gpvr"] = {**gpvr, **(out.get("gpvr") or {})}
            out["dbevc"] = {**dbevc, **(out.get("dbevc") or {})}
    return out


def compose_one(name: str, overrides: list[str]) -> dict:
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from omegaconf import OmegaConf

    from safemap_geo.utils.paths import config_dir

    GlobalHydra.instance().clear()
    with initialize_config_dir(str(config_dir()), version_base="1.3"):
        cfg = compose(name, overrides=overrides, return_hydra_config=True)
    GlobalHydra.instance().clear()
    hydra = OmegaConf.to_container(cfg.hydra, resolve=False)
    with_hydra = OmegaConf.to_container(cfg, resolve=False)
    with_hydra.pop("hydra")
    body = OmegaConf.create(with_hydra)
    if "output_dir" in body.get("paths", {}):
        body.paths.output_dir = "<hydra output dir>"
    plain = OmegaConf.to_container(body, resolve=True)
    snapshot = {"config": fill_defaults(plain)}
    # the order of the callbacks and loggers is the order they are built and called in
    snapshot["order"] = {k: list(plain.get(k) or {}) for k in ("callbacks", "logger")}
    snapshot["hydra"] = {k: hydra.get(k) for k in HYDRA_KEYS}
    if isinstance(snapshot["hydra"]["launcher"], dict):
        snapshot["hydra"]["launcher"] = snapshot["hydra"]["launcher"].get("_target_")
    return snapshot


def runs() -> dict[str, tuple[str, list[str]]]:
    """``{label: (primary config, overrides)}`` of every run config the project composes."""
    from safemap_geo.study.demo import build_stages, load_demo
    from safemap_geo.study.plan import build_config_study, load_study
    from safemap_geo.utils.paths import config_dir

    conf = Path(config_dir())
    out: dict[str, tuple[str, list[str]]] = {"train": ("train", []), "eval": ("eval", ["ckpt_path=x"])}
    for group, choices in {
        "model": ["maptr_lite", "safemap", "safemap_ray"],
        "data": ["synthroad", "nuscenes", "av2"],
        "logger": ["csv", "default", "tensorboard"],
        "trainer": ["cpu", "gpu", "ddp", "ddp_cpu"],
        "hparams_search": ["lr_wd"],
    }.items():
        for choice in choices:
            extra = ["data.root=/data"] if group == "data" and choice != "synthroad" else []
            out[f"train {group}={choice}"] = ("train", [f"{group}={choice}", *extra])
    for path in sorted((conf / "experiment").glob("*.yaml")):
        out[f"experiment={path.stem}"] = ("train", [f"experiment={path.stem}"])
    for path in sorted((conf / "ablation").glob("*.yaml")):
        for experiment in ("demo", "demo_safemap"):
            if path.stem != "base":
                ov = [f"experiment={experiment}", f"ablation={path.stem}"]
                out[f"ablation={path.stem} experiment={experiment}"] = ("train", ov)
    for stage in build_stages(load_demo()):
        if stage.module.endswith(("train", "evaluate")):
            out[f"demo: {stage.name}"] = (
                "train" if stage.module.endswith("train") else "eval",
                list(stage.overrides),
            )
    for path in sorted((conf / "study").glob("*.yaml")):
        for smoke in (False, True):
            for st in build_config_study(load_study(path.stem), smoke=smoke):
                if st.stage.module.endswith(("train", "evaluate")):
                    primary = "train" if st.stage.module.endswith("train") else "eval"
                    label = f"study {path.stem}{' --smoke' if smoke else ''}: {st.name}"
                    out[label] = (primary, list(st.stage.overrides))
    return out


def _flat(node: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(node, dict):
        items: dict[str, Any] = {}
        for k, v in node.items():
            items.update(_flat(v, f"{prefix}.{k}" if prefix else str(k)))
        return items or {prefix: {}}
    return {prefix: node}


def diff(a_path: str, b_path: str) -> int:
    """Print every label and key whose value differs between two snapshots; the number of differences."""
    a, b = json.loads(Path(a_path).read_text()), json.loads(Path(b_path).read_text())
    count = 0
    for label in sorted(set(a) | set(b)):
        if label not in a or label not in b:
            print(f"{label}: only in {'the second' if label in b else 'the first'}")
            count += 1
            continue
        fa, fb = _flat(a[label]), _flat(b[label])
        for key in sorted(set(fa) | set(fb)):
            if fa.get(key, "<absent>") != fb.get(key, "<absent>"):
                print(f"{label}: {key}: {fa.get(key, '<absent>')!r} -> {fb.get(key, '<absent>')!r}")
                count += 1
    print(f"{len(set(a) | set(b))} configs, {count} differences")
    return count


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", help="write the snapshot here")
    parser.add_argument("--diff", nargs=2, metavar=("A", "B"), help="compare two snapshots")
    args = parser.parse_args(argv)
    if args.diff:
        diff(*args.diff)
        return 0
    if not args.out:
        parser.error("give --out or --diff")
    snapshot = {label: compose_one(name, ov) for label, (name, ov) in runs().items()}
    Path(args.out).write_text(json.dumps(snapshot, indent=1, sort_keys=True, default=str))
    print(f"{len(snapshot)} configs -> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
