"""Evaluation conditions: which views a benchmark removes or corrupts, as strings and as model inputs.

Condition strings (the grammar of :mod:`safemap_geo.eval.conditions`):

- ``full``: every view available;
- ``missing:<CAM>``: camera ``CAM`` (a rig name) missing in the current frame (a sequence's previous frames
  keep it);
- ``persistent:<CAM>``: camera ``CAM`` missing in every frame of the item (a camera that failed and stays
  failed); on single-frame data the same as ``missing:<CAM>``;
- ``random:<k>``: ``k`` views missing, a fixed seeded combination per sample (``1 <= k < N``);
- ``persistent-random:<k>``: the combination of ``random:<k>``, missing in every frame of the item;
- ``corruption:<name>:<severity>``: MapBench corruption ``name`` (``data.corruptions.CORRUPTIONS``) at
  ``severity`` (``data.corruptions.SEVERITIES``), applied per sample seeded by the sample index; its returned
  view mask carries the views that ``camera_crash`` / ``frame_lost`` drop.

Condition groups, for ``eval.conditions``: ``full``, ``missing`` (every camera), ``persistent`` (every
camera), ``random`` (k = 1..N-1), ``corruption`` (every corruption x severity). Corruptions act on the current
frame only. A list may mix groups and single conditions.

Missing views are marked False in ``view_mask`` and also zeroed here (the model zeroes them too), so no
benchmark can leak a missing view.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import torch

from safemap_geo.eval.conditions import KINDS, Condition
from safemap_geo.eval.conditions import parse_condition as _parse
from safemap_geo.utils.seeding import make_generator

__all__ = ["GROUPS", "Condition", "condition_inputs", "expand_conditions", "parse_condition"]

GROUPS = ("full", "missing", "persistent", "random", "corruption")


def _corruption_tables() -> tuple[tuple[str, ...], tuple[object, ...]]:
    from safemap_geo.data.corrupt import mapbench

    return tuple(mapbench.CORRUPTIONS), tuple(mapbench.SEVERITIES)


def parse_condition(
    text: str,
    camera_names: Sequence[str],
    corruptions: Sequence[str] | None = None,
    severities: Sequence[object] | None = None,
) -> Condition:
    """:func:`safemap_geo.eval.conditions.parse_condition` against the rig's cameras and the corruption tables
    (``data.corruptions`` unless given); errors are prefixed with ``eval.conditions:``.

    Raises:
        ValueError: unknown kind, unknown camera, ``k`` outside ``[1, N-1]``, unknown corruption or severity.
    """
    if corruptions is None or severities is None:
        corruptions, severities = _corruption_tables()
    try:
        return _parse(text, list(camera_names), corruptions, severities)
    except ValueError as e:
        raise ValueError(f"eval.conditions: {e}; groups: {list(GROUPS)}") from None


def expand_conditions(
    spec: Sequence[str] | str,
    camera_names: Sequence[str],
    corruptions: Sequence[str] | None = None,
    severities: Sequence[object] | None = None,
) -> list[Condition]:
    """Expand groups and single conditions into a list of conditions, duplicates dropped, order kept.

    Args:
        spec: e.g. ``["full", "missing"]`` or ``["full", "random:2", "corruption:fog:easy"]``; a single string
            is one entry.
        camera_names: the rig's camera names (order of ``missing:`` rows).
    """
    if isinstance(spec, str):
        spec = [spec]
    if spec is None or len(spec) == 0:
        raise ValueError("eval.conditions must list at least one condition or group")
    out: list[Condition] = []
    for entry in spec:
        entry = str(entry)
        if entry in ("missing", "persistent"):
            items = [Condition(entry, camera=c) for c in camera_names]
        elif entry == "random":
            items = [Condition("random", k=k) for k in range(1, len(camera_names))]
        elif entry == "corruption":
            if corruptions is None or severities is None:
                corruptions, severities = _corruption_tables()
            items = [
                Condition("corruption", corruption=c, severity=s) for c in corruptions for s in severities
            ]
        else:
            items = [parse_condition(entry, camera_names, corruptions, severities)]
        out.extend(c for c in items if c not in out)
    return out


def condition_inputs(
    condition: Condition,
    images: torch.Tensor,
    camera_names: Sequence[str],
    sample_keys: Sequence[int],
    seed: int = 0,
    split: str = "val",
    corruption: Mapping[str, Any] | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The model inputs of a batch under ``condition``.

    Args:
        condition: a parsed condition.
        images: complete views (B, N, 3, H, W) float in [0, 1].
        camera_names: N names, the order of the views.
        sample_keys: B integer sample indices: they seed ``random:`` and corruption draws, so every model
            sees the same inputs for the same sample.
        seed: base seed of the ``random:`` combinations and the corruptions.
        split: data split name (passed to the corruptions: camera crash is fixed per split).
        corruption: keyword options of :func:`safemap_geo.data.corrupt.mapbench.corrupt` (``protocol``,
            ``native_size``: the cameras' native (H, W), ``resolution``); None: its defaults, images as
            native.

    Returns:
        ``(images (B, N, 3, H, W), view_mask (B, N) bool)``; missing views are zero. A corruption may leave a
        sample with no view at all (``frame_lost`` drops each view independently); callers handle that.
    """
    if images.ndim != 5 or images.shape[2] != 3:
        raise ValueError(f"images must have shape (B, N, 3, H, W), got {tuple(images.shape)}")
    b, n = images.shape[:2]
    if n != len(camera_names):
        raise ValueError(f"images have {n} views but the rig has {len(camera_names)} cameras")
    if len(sample_keys) != b:
        raise ValueError(f"need {b} sample keys for a batch of {b}, got {len(sample_keys)}")
    mask = torch.ones(b, n, dtype=torch.bool, device=images.device)
    if condition.kind == "full":
        return images, mask
    if condition.kind in ("missing", "persistent"):
        mask[:, list(camera_names).index(condition.camera)] = False
    elif condition.kind in ("random", "persistent-random"):
        from safemap_geo.lit.view_masking import sample_view_mask

        for i, key in enumerate(sample_keys):  # persistent-random:k draws random:k's combination
            g = make_generator(seed, "random", condition.k, int(key))
            mask[i] = sample_view_mask(n, condition.k, g).to(mask.device)
    elif condition.kind == "corruption":
        from safemap_geo.data.corrupt.mapbench import corrupt

        images, vm = corrupt(
            images,
            condition.corruption,
            condition.severity,
            seed=int(seed),
            index=[int(k) for k in sample_keys],
            split=split,
            **dict(corruption or {}),
        )
        mask = vm.to(device=images.device, dtype=torch.bool)
    else:
        raise ValueError(f"unknown condition kind {condition.kind!r}; known: {list(KINDS)}")
    return images * mask[:, :, None, None, None].to(images.dtype), mask
