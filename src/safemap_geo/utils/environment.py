"""What a run computes on: library versions, the CPU's vector instruction level, the torch thread count.

Two runs of the same config and seed compute the same floats only where these agree: torch, MKL and oneDNN
pick their kernels by the CPU's instruction level (``torch.backends.cpu.get_cpu_capability()``: AVX512,
AVX2, ...), and a CPU kernel split over another number of threads sums in another order. Training records
them per start in ``<run>/environment.json`` (:func:`record_start`) and an evaluation per scoring in its
report's folder (:func:`record_evaluation`), so a number can be traced to the machine that produced it and a
resume on another setting is flagged (docs/reliability.md).
"""

from __future__ import annotations

import datetime
import os
import platform
from importlib import metadata
from typing import Any

__all__ = [
    "COMPUTE_KEYS",
    "ENVIRONMENT_FILE",
    "compute_differences",
    "environment_info",
    "record_evaluation",
    "record_start",
]

ENVIRONMENT_FILE = "environment.json"
# the entries whose change changes the floats a run computes
COMPUTE_KEYS = ("torch", "cpu_capability", "torch_threads", "cuda_device")
# looked up by distribution name (torch's version comes from the build actually imported)
_PACKAGES = ("kornia", "lightning", "numpy", "opencv-contrib-python-headless")


def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def environment_info() -> dict[str, Any]:
    """``{python, <package versions>, cpu, logical_cpus, cpu_capability, torch_threads, cuda_device}`` of this
    process now (``cuda_device`` None without a GPU)."""
    import torch

    info: dict[str, Any] = {"python": platform.python_version(), "torch": torch.__version__}
    info.update({p: _version(p) for p in _PACKAGES})
    info.update(
        cpu=_cpu_model(),
        logical_cpus=os.cpu_count(),
        cpu_capability=torch.backends.cpu.get_cpu_capability(),
        torch_threads=torch.get_num_threads(),
        cuda_device=torch.cuda.get_device_name(0) if torch.cuda.is_available() else None,
    )
    return info


def compute_differences(before: dict[str, Any], now: dict[str, Any]) -> list[str]:
    """``"key a -> b"`` for each :data:`COMPUTE_KEYS` entry that differs between two environments."""
    return [f"{k} {before.get(k)} -> {now.get(k)}" for k in COMPUTE_KEYS if before.get(k) != now.get(k)]


def record_start(run_dir: str | os.PathLike, step: int) -> tuple[dict[str, Any], list[str]]:
    """Append this process's environment, with the global ``step`` the run starts (or resumes) at, to
    ``<run_dir>/environment.json`` (a list, one entry per start, written atomically).

    Returns the entry and :func:`compute_differences` from the previous start (empty for the first one). A
    file that is not such a list is set aside as ``environment.json.unreadable`` and a new list begins.
    """
    entry = {"start_step": int(step), **_now()}
    starts = [e for e in _append(run_dir, entry) if "start_step" in e]  # not the evaluations of that folder
    differences = compute_differences(starts[-1], entry) if starts else []
    return entry, differences


def record_evaluation(out_dir: str | os.PathLike, scored: dict[str, Any]) -> dict[str, Any]:
    """Append this process's environment, with what it scored (``scored``: e.g. ``evaluation`` (the model
    name), ``seed``, ``checkpoint``, ``step``, ``split``), to ``<out_dir>/environment.json``, in the folder
    of the report the scores go to; returns the entry."""
    entry = {**scored, **_now()}
    _append(out_dir, entry)
    return entry


def _now() -> dict[str, Any]:
    return {"time": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"), **environment_info()}


def _append(folder: str | os.PathLike, entry: dict[str, Any]) -> list[dict[str, Any]]:
    from safemap_geo.utils.io import append_json_record

    return append_json_record(os.path.join(os.fspath(folder), ENVIRONMENT_FILE), entry)
