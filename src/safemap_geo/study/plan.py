"""The plan of a study (``safemap-study`` / ``make study``): seeded comparisons of SafeMap against its
controls, read from config.

A study is a file ``conf/study/<name>.yaml`` (or any YAML path): a reference baseline, the arms (each a
fine-tuning experiment plus the overrides that make the arm), seeds, steps, the evaluation split and the
conditions. Every arm fine-tunes the same reference checkpoint; every run's ``last.ckpt`` (the same number of
steps in every arm, no selection on validation) is evaluated into one ``<out>/report.json`` whose rows carry
the training seed, so the summary is a mean ± std over seeds.

- ``robust`` (the default, ``make study``): view masking alone, SafeMap with the image-space and the ray-space
  sampler (two seeds), and the G-PVR-only / D-BEVC-only ablations (first seed);
- ``decisive`` (docs/temporal.md): naive vs informed masking controls, SafeMap image vs ray, sequence arms
  with BEV fusion and temporal ray G-PVR, with the AP split by wedge group.

::

    python -m safemap_geo.cli.study --jobs 2         # two stages at once (threads: the study file's)
    python -m safemap_geo.cli.study --list           # print the commands only
    python -m safemap_geo.cli.study --seeds 0 --override trainer.max_steps=300
    python -m safemap_geo.cli.study --study decisive --list
    python -m safemap_geo.cli.study --study decisive --smoke --out /tmp/s --seeds 0 --arms temporal-ray-gpvr

Finished stages leave a marker in ``<out>/.done/``, so a rerun skips them (delete the folder to redo them),
and training stages pass ``ckpt_path=last``: an interrupted training resumes. The reference's training is a
stage like the others: a reference that exists but has not reached its planned steps (a study interrupted
while training it, or one trained elsewhere and cut short) is trained on to them, and one that has them
resumes and stops at once; ``--status`` shows each stage's state. SIGTERM stops the running stages (a
training writes ``last.ckpt``) and starts nothing new. Every stage process that ends is recorded with its
wall and CPU time in ``<out>/cost.json``; ``--status`` and ``--summary`` add up what the study has spent.
``--smoke`` runs a study at toy size, a few steps per stage, to check the whole chain; ``--arms`` keeps some
arms only.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

from safemap_geo.lit.feature_swap import SWAP_MODES
from safemap_geo.lit.scoring import ALSO
from safemap_geo.study.runner import Stage, StudyStage

__all__ = ["DEFAULT_STUDY", "REFERENCE_RUN", "build_config_study", "load_study"]

REFERENCE_RUN = "runs/reference/baseline"


_STUDY_KEYS = {
    "out",
    "compare",
    "reference",
    "split",
    "eval_size",
    "seeds",
    "protocol",
    "screen_steps",
    "wedge_split",
    "sequence",
    "conditions",
    "also",
    "arms",
    "smoke",
    "threads",
    "reference_threads",
}
DEFAULT_STUDY = "robust"
_ARM_KEYS = {"name", "experiment", "overrides", "decides", "sequence", "swaps"}
#: the feature swaps an arm may be scored under besides its own G-PVR output (``eval.gpvr_swap``)
ARM_SWAPS = tuple(m for m in SWAP_MODES if m != "none")
_COMPARE_KEYS = {"a", "b", "conditions", "target", "label"}


def load_study(name: str) -> dict:
    """The study spec of ``conf/study/<name>.yaml`` (or of a YAML file path), as plain containers, checked.

    Raises:
        ValueError: no such study, unknown keys, an arm without name / experiment, duplicate arm names.
    """
    from omegaconf import OmegaConf

    from safemap_geo.utils.paths import config_dir

    path = name if name.endswith((".yaml", ".yml")) else os.path.join(config_dir(), "study", f"{name}.yaml")
    if not os.path.isfile(path):
        known = sorted(f[:-5] for f in os.listdir(os.path.join(config_dir(), "study")) if f.endswith(".yaml"))
        raise ValueError(f"study {name!r}: no file {path} (known studies: {known})")
    spec = OmegaConf.to_container(OmegaConf.load(path), resolve=True)
    if not isinstance(spec, dict):
        raise ValueError(f"study {path}: not a mapping")
    unknown = set(spec) - _STUDY_KEYS
    if unknown:
        raise ValueError(f"study {path}: unknown keys {sorted(unknown)}; known: {sorted(_STUDY_KEYS)}")
    arms = spec.get("arms") or []
    if not arms:
        raise ValueError(f"study {path}: needs at least one arm")
    names = []
    for arm in arms:
        if not isinstance(arm, dict) or not arm.get("name") or not arm.get("experiment"):
            raise ValueError(f"study {path}: every arm needs a name and an experiment, got {arm!r}")
        bad = set(arm) - _ARM_KEYS
        if bad:
            raise ValueError(
                f"study {path}: arm {arm['name']!r} has unknown keys {sorted(bad)}; known: "
                f"{sorted(_ARM_KEYS)}"
            )
        bad_swaps = sorted(set(arm.get("swaps") or ()) - set(ARM_SWAPS))
        if bad_swaps:
            raise ValueError(
                f"study {path}: arm {arm['name']!r} has unknown swaps {bad_swaps}; known: {list(ARM_SWAPS)}"
            )
        names.append(arm["name"])
    if len(set(names)) != len(names):
        raise ValueError(f"study {path}: duplicate arm names in {names}")
    for c in spec.get("compare") or []:
        if not isinstance(c, dict) or set(c) - _COMPARE_KEYS or not {"a", "b"} <= set(c):
            raise ValueError(
                f"study {path}: a comparison needs a and b (keys {sorted(_COMPARE_KEYS)}), got {c!r}"
            )
        # arms (they share the seeds) or an arm's swapped scores (<arm>@<mode>, one of its swaps)
        swapped = {f"{a['name']}@{m}" for a in arms for m in a.get("swaps") or ()}
        unknown_arms = sorted({c["a"], c["b"]} - set(names) - swapped)
        if unknown_arms:
            raise ValueError(f"study {path}: comparison {c!r} names unknown arms {unknown_arms}")
        if c.get("target") is not None and not isinstance(c["target"], (int, float)):
            raise ValueError(f"study {path}: comparison target must be a number of mAP points, got {c!r}")
    for key in ("threads", "reference_threads"):
        value = spec.get(key)
        if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
            raise ValueError(
                f"study {path}: {key} must be an integer >= 1 (torch threads per stage), got {value!r}"
            )
    return spec


def _conditions(items) -> str:
    return "eval.conditions=[" + ",".join(f'"{c}"' if ":" in str(c) else str(c) for c in items) + "]"


def _resolve(spec: dict, out, seeds, smoke, arms, reference, eval_size) -> dict:
    """The study's settings after the caller's replacements, checked."""
    seeds = list(seeds if seeds is not None else spec.get("seeds", [0]))
    if not seeds or len(set(seeds)) != len(seeds) or any(int(x) < 0 for x in seeds):
        raise ValueError(f"study: seeds must be distinct non-negative integers, got {seeds}")
    missing = sorted(set(arms or ()) - {a["name"] for a in spec["arms"]})
    if missing:
        raise ValueError(f"study: unknown arms {missing}; this study has {[a['name'] for a in spec['arms']]}")
    out = out or spec.get("out", "runs/study")
    ref = spec.get("reference", {})
    size = int(eval_size if eval_size is not None else spec.get("eval_size", 200))
    if size < 1:
        raise ValueError(f"study: the evaluation size must be >= 1, got {size}")
    split = str(spec.get("split", "test"))
    threads = int(spec.get("threads") or 1)
    tiny = spec.get("smoke", {}) if smoke else {}
    wedge = ("eval.wedge_split=true",) if spec.get("wedge_split", True) else ()
    return {
        "out": out,
        "seeds": seeds,
        "arms": [a for a in spec["arms"] if arms is None or a["name"] in arms],
        # a smoke run has a toy reference of its own, never the real one
        "ref_run": f"{out}/reference" if smoke else reference or ref.get("run", REFERENCE_RUN),
        "ref_exp": ref.get("experiment", "reference"),
        "threads": threads,
        "ref_threads": int(spec.get("reference_threads") or threads),
        "conds": spec.get("conditions", {}),
        "also": _also(spec.get("also") or {}),
        "first": [] if smoke else list(spec.get("conditions", {}).get("first_seed", [])),
        "tiny_train": tuple(tiny.get("train", [])),
        "tiny_eval": tuple(tiny.get("eval", [])),
        "common_eval": (
            f"split={split}",
            f"data.{split}_size={size}",
            "eval.num_vis=0",
            *wedge,
            "eval.save_matches=true",  # the match records of the summary's scene bootstrap
            f"hydra.run.dir={out}",
        ),
    }


def _also(spec: dict) -> dict[str, tuple[str, ...]]:
    """``also: {single: [...], sequence: [...]}`` as the evaluation override of each kind of arm."""
    unknown = sorted(set(spec) - {"single", "sequence"})
    if unknown:
        raise ValueError(f"study: also takes the kinds single and sequence, got {unknown}")
    for kind, names in spec.items():
        bad = sorted(set(map(str, names or ())) - set(ALSO))
        if bad:
            raise ValueError(f"study: also.{kind} names unknown metrics {bad}; known: {list(ALSO)}")
    return {kind: (f"eval.also=[{','.join(map(str, names))}]",) for kind, names in spec.items() if names}


def _evaluation(
    name: str, ckpt: str, label: str, conditions, s: dict, after: str, extra: Sequence[str] = ()
) -> StudyStage:
    overrides = (
        f"ckpt_path={ckpt}",
        f"model_name={label}",
        _conditions(conditions),
        *extra,
        *s["common_eval"],
    )
    return StudyStage(
        Stage(name, "safemap_geo.cli.evaluate", (*overrides, *s["tiny_eval"])),
        after=(after,),
        threads=s["threads"],
    )


def _reference_stages(s: dict) -> list[StudyStage]:
    train = Stage(
        "train baseline",
        "safemap_geo.cli.train",
        (f"experiment={s['ref_exp']}", f"hydra.run.dir={s['ref_run']}", "ckpt_path=last", *s["tiny_train"]),
        takes_extra=False,
    )
    conditions = [*s["conds"].get("single", ["full"]), *s["first"]]
    last = f"{s['ref_run']}/checkpoints/last.ckpt"
    return [
        StudyStage(train, threads=s["ref_threads"]),
        _evaluation("evaluate baseline", last, "baseline", conditions, s, "train baseline"),
    ]


def _arm_stages(spec: dict, s: dict, arm: dict, seed: int) -> list[StudyStage]:
    """Fine-tune the reference as ``arm`` with ``seed``, then score its last checkpoint."""
    name, run = arm["name"], f"{s['out']}/{arm['name']}-s{seed}"
    seq = bool(arm.get("sequence"))
    screen = spec.get("screen_steps", 1200)
    steps = () if arm.get("decides") or screen is None else (f"trainer.max_steps={int(screen)}",)
    protocol = (f"protocol={spec['protocol']}",) if spec.get("protocol") else ()
    train = f"train {name} s{seed}"
    overrides = (
        f"experiment={arm['experiment']}",
        *protocol,
        f"model_name={name}",
        f"seed={seed}",
        f"model.init_from={s['ref_run']}/checkpoints/last.ckpt",
        *((spec["sequence"],) if seq else ()),
        *arm.get("overrides", []),
        *steps,
        f"hydra.run.dir={run}",
        "ckpt_path=last",
        *s["tiny_train"],
    )
    conditions = list(s["conds"].get("sequence" if seq else "single", ["full", "missing"]))
    if arm.get("decides") and seed == s["seeds"][0]:
        conditions += s["first"]
    also = s["also"].get("sequence" if seq else "single", ())
    last = f"{run}/checkpoints/last.ckpt"
    swapped = list(s["conds"].get("swap", ["missing"]))
    return [
        StudyStage(
            Stage(train, "safemap_geo.cli.train", overrides, takes_extra=True),
            after=("train baseline",),
            threads=s["threads"],
        ),
        _evaluation(f"evaluate {name} s{seed}", last, name, conditions, s, train, also),
        *(
            _evaluation(
                f"evaluate {name}@{mode} s{seed}",
                last,
                f"{name}@{mode}",
                swapped,
                s,
                train,
                (f"eval.gpvr_swap={mode}",),
            )
            for mode in arm.get("swaps") or ()
        ),
    ]


def build_config_study(
    spec: dict,
    out: str | None = None,
    seeds: Sequence[int] | None = None,
    smoke: bool = False,
    arms: Sequence[str] | None = None,
    reference: str | None = None,
    eval_size: int | None = None,
) -> list[StudyStage]:
    """The stages of a study spec (:func:`load_study`): train the reference, then the first seed of every
    arm (deciding arms first), the reference's evaluation (it only scores the baseline and the mCE
    reference, which no comparison waits for), then the further seeds of the deciding arms.

    Deciding arms (``decides: true``) run every seed at their experiment's steps; the others run the first
    seed at ``screen_steps`` (null: their experiment's steps). Sequence arms (``sequence: true``) train and
    evaluate with the spec's ``sequence`` override and its sequence conditions. The first seed of a deciding
    arm and the reference also get the ``first_seed`` conditions (corruptions; dropped with ``smoke``). An
    arm's ``swaps`` (``mean`` | ``oracle_covered`` | ``oracle``) score its checkpoints again with G-PVR's
    output replaced (``eval.gpvr_swap``), under the ``swap`` conditions (default ``[missing]``), as
    ``<arm>@<mode>``. Every evaluation scores the run's last checkpoint on ``split``, with the AP split by
    wedge group unless ``wedge_split: false``, into ``<out>/report.json``, and saves its match records for
    the summary's scene bootstrap. ``reference`` / ``eval_size`` replace the spec's reference run and
    evaluation size.

    Every stage runs with a fixed torch thread count, ``threads`` (default 1), the reference's training with
    ``reference_threads`` (default ``threads``): a CPU kernel split over another number of threads sums in
    another order, so the count is part of what a stage computes and must not follow the machine's cores or
    which stages happen to run beside it.
    """
    s = _resolve(spec, out, seeds, smoke, arms, reference, eval_size)
    # the first seed of every arm (deciding arms first) comes before the further seeds of the deciding arms,
    # so a partial study has every arm's first-seed result
    first, chosen = s["seeds"][0], s["arms"]
    runs = [(a, first) for a in chosen if a.get("decides")]
    runs += [(a, first) for a in chosen if not a.get("decides")]
    train_ref, evaluate_ref = _reference_stages(s)
    stages = [train_ref]
    for arm, seed in runs:
        stages += _arm_stages(spec, s, arm, seed)
    stages.append(evaluate_ref)
    for arm, seed in [(a, x) for x in s["seeds"][1:] for a in chosen if a.get("decides")]:
        stages += _arm_stages(spec, s, arm, seed)
    return stages
