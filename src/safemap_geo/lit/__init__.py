"""Lightning wiring: the LightningModule, view masking, evaluation conditions and benchmarks, checkpoints.

- :class:`MapLitModule` (``module``): training/validation steps, Chamfer AP at validation epoch end.
- :class:`ViewMasking` (``view_masking``): seeded per-sample random view dropping for training.
- ``conditions``: ``full`` / ``missing:<CAM>`` / ``random:<k>`` / ``corruption:<name>:<severity>`` strings,
  groups and model inputs; ``benchmark.run_benchmark`` scores a model under each.
- ``checkpoint``: :class:`AtomicModelCheckpoint`, one checkpoint resolver (``find_checkpoint(path, prefer)``),
  ``weights_only`` loading; ``trusted``: the registry of ``_target_``s a checkpoint may name (SECURITY.md).
- ``factories`` / ``schedules`` / ``builders``: Hydra ``_target_`` helpers and the run builders.
- ``reporting``: report files of ``safemap-eval`` / ``safemap-report``.

Imports go downwards only: ``models``, ``data``, ``eval``, ``geometry``, ``viz``, ``utils``.
"""

from safemap_geo.lit.benchmark import BenchmarkResult, run_benchmark
from safemap_geo.lit.checkpoint import (
    AtomicModelCheckpoint,
    find_checkpoint,
    load_checkpoint,
    resolve_ckpt_path,
)
from safemap_geo.lit.conditions import GROUPS, Condition, condition_inputs, expand_conditions, parse_condition
from safemap_geo.lit.module import MapLitModule
from safemap_geo.lit.schedules import WarmupCosine, warmup_cosine
from safemap_geo.lit.view_masking import ViewMasking, sample_view_mask

__all__ = [
    "GROUPS",
    "AtomicModelCheckpoint",
    "BenchmarkResult",
    "Condition",
    "MapLitModule",
    "ViewMasking",
    "WarmupCosine",
    "condition_inputs",
    "expand_conditions",
    "find_checkpoint",
    "load_checkpoint",
    "parse_condition",
    "resolve_ckpt_path",
    "run_benchmark",
    "sample_view_mask",
    "warmup_cosine",
]
