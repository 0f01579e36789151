"""The model summary printed when training starts: each top-level module's type, parameters and mode, and the
totals, without Lightning's FLOPs column (Lightning counts FLOPs only through an ``example_input_array``,
which a model fed a batch dict has none of, so the column would read 0)."""

from __future__ import annotations

from typing import Any

from lightning.pytorch.callbacks import ModelSummary
from lightning.pytorch.utilities.model_summary import get_human_readable_count

from safemap_geo.utils.logging import get_logger

__all__ = ["ParameterSummary", "summary_table"]

log = get_logger("safemap_geo.lit.summary")

_COLUMNS = ("Name", "Type", "Params", "Mode")


def summary_table(
    summary_data: list[tuple[str, list[str]]],
    total_parameters: int,
    trainable_parameters: int,
    model_size: float,
) -> str:
    """The summary as text: one row per module (the columns of :data:`_COLUMNS` that ``summary_data``,
    Lightning's ``(column name, values)`` list, holds), then the parameter totals and their size in MB."""
    columns = [(name, values) for name, values in summary_data if name in _COLUMNS]
    widths = [max(len(name), *(len(v) for v in values)) for name, values in columns]
    lines = ["  ".join(name.ljust(w) for (name, _), w in zip(columns, widths, strict=True)).rstrip()]
    rows = zip(*(values for _, values in columns), strict=True) if columns else ()
    lines += ["  ".join(v.ljust(w) for v, w in zip(row, widths, strict=True)).rstrip() for row in rows]
    lines += [
        f"trainable params: {get_human_readable_count(int(trainable_parameters))}",
        f"non-trainable params: {get_human_readable_count(int(total_parameters - trainable_parameters))}",
        f"total params: {get_human_readable_count(int(total_parameters))} ({model_size:,.3f} MB)",
    ]
    return "\n".join(lines)


class ParameterSummary(ModelSummary):
    """Lightning's :class:`~lightning.pytorch.callbacks.ModelSummary`, logged as :func:`summary_table`."""

    @staticmethod
    def summarize(
        summary_data: list[tuple[str, list[str]]],
        total_parameters: int,
        trainable_parameters: int,
        model_size: float,
        total_training_modes: dict[str, int],
        total_flops: int = 0,
        **summarize_kwargs: Any,
    ) -> None:
        table = summary_table(summary_data, total_parameters, trainable_parameters, model_size)
        log.info("model:\n%s", table)
