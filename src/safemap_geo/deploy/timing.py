"""Side-by-side timing of an exported map model in onnxruntime against the eager PyTorch model.

Timings on a shared machine drift with its load, so every case is timed once per round, round-robin, and
the reported time of a case is its median over the rounds: a load change hits all cases alike. The view
mask of round ``r`` has camera ``r mod N`` missing (or no view missing), so every camera is covered.

- :func:`interleaved_median_ms`: the median milliseconds of several cases ``fn(view_mask)``;
- :func:`compare_speed`: eager model against its :class:`~safemap_geo.deploy.onnx.OnnxMapRunner` at batch 1,
  as a :class:`SpeedReport` (``ratio = eager_ms / ort_ms``, above 1 when the export is faster).
"""

from __future__ import annotations

import statistics
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass
from time import perf_counter
from typing import Any

import torch

__all__ = ["SpeedReport", "compare_speed", "cycling_mask", "interleaved_median_ms"]


def cycling_mask(round_index: int, num_cameras: int, missing: bool = True) -> torch.Tensor:
    """The (1, N) bool view mask of a round: camera ``round_index mod N`` missing (``missing``) or none."""
    if num_cameras < 2:
        raise ValueError(f"cycling_mask needs at least 2 cameras, got {num_cameras}")
    mask = torch.ones(1, num_cameras, dtype=torch.bool)
    if missing:
        mask[0, round_index % num_cameras] = False
    return mask


def interleaved_median_ms(
    cases: Mapping[str, Callable[[torch.Tensor], Any]],
    num_cameras: int,
    warmup: int = 3,
    repeats: int = 20,
    missing: bool = True,
) -> dict[str, float]:
    """Median milliseconds of each case ``fn(view_mask (1, N) bool)``, timed round-robin (module docstring).

    Args:
        cases: name -> function of the round's view mask.
        num_cameras: N.
        warmup: untimed rounds first.
        repeats: timed rounds (>= 1).
        missing: one camera missing per round (cycling), else none.
    """
    if repeats < 1 or warmup < 0:
        raise ValueError(f"repeats must be >= 1 and warmup >= 0, got {repeats} and {warmup}")
    times: dict[str, list[float]] = {k: [] for k in cases}
    with torch.inference_mode():
        for r in range(-warmup, repeats):
            mask = cycling_mask(r, num_cameras, missing)
            for name, fn in cases.items():
                start = perf_counter()
                fn(mask)
                if r >= 0:
                    times[name].append(perf_counter() - start)
    return {k: statistics.median(v) * 1e3 for k, v in times.items()}


@dataclass(frozen=True)
class SpeedReport:
    """Eager PyTorch against onnxruntime at batch 1 on this machine (medians of interleaved rounds)."""

    eager_ms: float
    ort_ms: float
    ratio: float  # eager_ms / ort_ms
    torch_threads: int
    ort_threads: int | None  # onnxruntime intra-op threads (None: its default, every physical core)
    repeats: int
    missing: bool  # one camera missing per round (cycling)

    def as_dict(self) -> dict[str, Any]:
        """The report as a JSON-ready dict."""
        return asdict(self)

    def line(self) -> str:
        """One human-readable line."""
        views = "one view missing" if self.missing else "all views"
        return (
            f"onnxruntime {self.ort_ms:.1f} ms vs eager PyTorch {self.eager_ms:.1f} ms at batch 1, {views}, "
            f"torch {self.torch_threads} thread(s), onnxruntime {self.ort_threads or 'default'} thread(s), "
            f"median of {self.repeats} interleaved rounds: {self.ratio:.2f}x"
        )


def compare_speed(
    model: torch.nn.Module,
    runner: Any,
    repeats: int = 20,
    warmup: int = 3,
    missing: bool = True,
    seed: int = 0,
) -> SpeedReport:
    """Time ``model`` (eager, its current torch thread count) and ``runner`` side by side at batch 1.

    Args:
        model: the eager map model (``model(images, view_mask)``), in eval mode.
        runner: its :class:`~safemap_geo.deploy.onnx.OnnxMapRunner` (``runner.threads`` intra-op threads).
        repeats, warmup, missing: see :func:`interleaved_median_ms`.
        seed: of the random images.
    """
    n = len(model.rig)
    h, w = model.rig.image_size
    images = torch.rand(1, n, 3, h, w, generator=torch.Generator().manual_seed(int(seed)))
    med = interleaved_median_ms(
        {"eager": lambda m: model(images, m), "ort": lambda m: runner(images, m)}, n, warmup, repeats, missing
    )
    return SpeedReport(
        med["eager"],
        med["ort"],
        med["eager"] / med["ort"],
        torch.get_num_threads(),
        runner.threads,
        repeats,
        missing,
    )
