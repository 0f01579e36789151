"""Hybrid one-to-many matching (MapTRv2): extra training-only queries matched to the GT repeated K times.

The extra queries are a second group beside the ``num_vec`` one-to-one queries. They share every layer of the
decoder, but self-attention between the two groups is masked (:func:`group_mask`), so the one-to-one queries
compute exactly what they would without the extra group. Only training runs the extra group: evaluation,
inference and the exported graph read the one-to-one queries alone. The extra group's loss is the set loss of
:class:`~safemap_geo.models.losses.MapCriterion` against every GT instance repeated K times
(:func:`repeat_targets`), times ``weight``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, NamedTuple

import torch

__all__ = ["OneToMany", "group_mask", "repeat_targets"]


class OneToMany(NamedTuple):
    """``queries`` extra training-only queries (0: off), each GT repeated ``k`` times, loss ``weight``
    (MapTRv2: 300, 6, 1)."""

    queries: int = 0
    k: int = 6
    weight: float = 1.0

    @property
    def enabled(self) -> bool:
        return self.queries > 0

    @classmethod
    def parse(cls, spec: OneToMany | Mapping[str, Any] | None) -> OneToMany:
        """A checked :class:`OneToMany` from a mapping ``{queries, k, weight}`` (missing keys: defaults) or
        None (off); ValueError names a bad key or value."""
        if spec is None:
            return cls()
        if isinstance(spec, cls):
            return spec
        if not isinstance(spec, Mapping):
            raise ValueError(
                f"one_to_many must be a mapping {{queries, k, weight}} or null, got {type(spec).__name__}"
            )
        unknown = set(spec) - set(cls._fields)
        if unknown:
            raise ValueError(f"one_to_many: unknown keys {sorted(unknown)}; known: {list(cls._fields)}")
        merged = {**cls()._asdict(), **dict(spec)}
        for key in ("queries", "k"):
            value = merged[key]
            if (
                isinstance(value, bool)
                or not isinstance(value, int)
                or value < (0 if key == "queries" else 1)
            ):
                raise ValueError(
                    f"one_to_many.{key} must be an integer >= {0 if key == 'queries' else 1}, got {value!r}"
                )
        weight = merged["weight"]
        if isinstance(weight, bool) or not isinstance(weight, int | float) or not float(weight) >= 0.0:
            raise ValueError(f"one_to_many.weight must be a number >= 0, got {weight!r}")
        return cls(int(merged["queries"]), int(merged["k"]), float(weight))


def group_mask(num_one: int, num_extra: int, device: torch.device | None = None) -> torch.Tensor:
    """(V + E, V + E) bool attention mask, True where a query may not attend: between the ``num_one``
    one-to-one queries and the ``num_extra`` one-to-many queries, in both directions."""
    group = torch.arange(num_one + num_extra, device=device) >= num_one
    return group[:, None] != group[None, :]


def repeat_targets(targets: list[dict[str, torch.Tensor]], k: int) -> list[dict[str, torch.Tensor]]:
    """Each sample's matching targets (``labels`` (K,), ``points``, ``perms``, ``perm_valid``) with every GT
    instance repeated ``k`` times (instance-major: the copies of GT 0 first); other keys are dropped."""
    keys = ("labels", "points", "perms", "perm_valid")
    return [{key: t[key].repeat_interleave(k, dim=0) for key in keys} for t in targets]
