"""A study's bookkeeping on disk: the stage markers (``<out>/.done/<stage>``) and the cost ledger
(``<out>/cost.json``).

The ledger holds one record per stage process that ended, finished, failed or stopped: its wall time, the
CPU time the process and the processes it waited for used, and its thread count. A stage that is stopped and
resumed has one record per part, so the ledger adds up everything a study spent, redone evaluations
included. A process killed with SIGKILL, with the runner, leaves no record.
"""

from __future__ import annotations

import os

__all__ = ["COST_FILE", "cost_summary", "marker_path", "record_cost"]

COST_FILE = "cost.json"


def marker_path(markers: str | os.PathLike | None, name: str) -> str | None:
    """The marker file of stage ``name`` in the folder ``markers`` (None without one)."""
    if markers is None:
        return None
    return os.path.join(os.fspath(markers), "".join(c if c.isalnum() or c in "-_+." else "_" for c in name))


def record_cost(
    out: str | os.PathLike,
    name: str,
    started: float,
    wall_s: float,
    cpu_s: float,
    threads: int | None,
    exit_code: int,
) -> None:
    """Append one ended stage process to ``<out>/cost.json`` (``started``: its start, seconds since the
    epoch; ``cpu_s``: its user + system CPU time; ``threads``: its torch thread count, None for the
    environment's)."""
    import datetime

    from safemap_geo.utils.io import append_json_record

    append_json_record(  # creates <out> when needed
        os.path.join(os.fspath(out), COST_FILE),
        {
            "stage": name,
            "started": datetime.datetime.fromtimestamp(started, datetime.UTC).isoformat(timespec="seconds"),
            "wall_s": round(float(wall_s), 1),
            "cpu_s": round(float(cpu_s), 1),
            "threads": threads,
            "exit": int(exit_code),
        },
    )


def _arm_of(stage: str) -> str:
    """``train safemap-ray s1`` -> ``safemap-ray``; ``evaluate baseline`` -> ``baseline``."""
    words = stage.split(" ")[1:]
    if len(words) > 1 and words[-1][:1] == "s" and words[-1][1:].isdigit():
        words = words[:-1]
    return " ".join(words) or stage


def cost_summary(out: str | os.PathLike) -> str:
    """What the study has spent so far, from ``<out>/cost.json``: per arm, its training and evaluation
    core-hours (wall time x thread count: the cores the stage held) and CPU-hours (measured use), and the
    total; empty when there is no ledger. Stages with no thread count of their own count their CPU time as
    their core time."""
    import json

    path = os.path.join(os.fspath(out), COST_FILE)
    if not os.path.isfile(path):
        return ""
    try:
        with open(path, encoding="utf-8") as fh:
            records = json.load(fh)
        arms: dict[str, dict[str, float]] = {}
        for r in records:
            kind = "train" if r["stage"].startswith("train") else "evaluate"
            held = r["wall_s"] * r["threads"] if r["threads"] else r["cpu_s"]
            a = arms.setdefault(_arm_of(r["stage"]), {"train": 0.0, "evaluate": 0.0, "cpu": 0.0, "parts": 0})
            a[kind] += held / 3600
            a["cpu"] += r["cpu_s"] / 3600
            a["parts"] += 1
    except (ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"study: {path} is not a cost ledger ({exc})") from None
    lines = [
        "| arm | training, core-h | evaluation, core-h | CPU-h used | processes |",
        "|:---|---:|---:|---:|---:|",
    ]
    total = {"train": 0.0, "evaluate": 0.0, "cpu": 0.0, "parts": 0}
    for arm, a in arms.items():
        lines.append(f"| {arm} | {a['train']:.2f} | {a['evaluate']:.2f} | {a['cpu']:.2f} | {a['parts']} |")
        for k in total:
            total[k] += a[k]
    t = total
    lines.append(f"| **total** | {t['train']:.2f} | {t['evaluate']:.2f} | {t['cpu']:.2f} | {t['parts']} |")
    return "\n".join(lines) + "\n"
