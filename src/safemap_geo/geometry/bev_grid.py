"""The BEV raster over the map window, and every conversion between its coordinate systems.

Layout (docs/ARCHITECTURE.md): a raster ``(Hb, Wb)`` whose rows run along ego x with row 0 at the front edge
(``x = x_max``) and whose columns run along ego y with column 0 at the left edge (``y = y_max``). Cell
``(row, col)`` has its centre at ``x = x_max - (row + 0.5) * dx``, ``y = y_max - (col + 0.5) * dy`` with
``(dx, dy) = cell_size``; fractional ``(row, col)`` follow the same affine map.

Coordinate systems, all with the last axis of size 2:

- metric ``(x, y)`` in metres, ego frame;
- normalised ``(x_n, y_n)`` in [0, 1] over the window: ``x_n = (x - x_min) / (x_max - x_min)``, likewise y
  (the model heads' output space);
- cell ``(row, col)``, continuous, centre of the top-left cell at ``(0, 0)``;
- grid_sample ``(gx, gy)`` in [-1, 1] for ``F.grid_sample(raster (.., Hb, Wb), align_corners=False)``:
  ``gx`` follows columns (``-y``), ``gy`` follows rows (``-x``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from kornia.geometry import create_meshgrid

__all__ = ["DEFAULT_RESOLUTION", "WINDOW", "BevGrid"]

#: the map window ``((x_min, x_max), (y_min, y_max))`` in ego metres: 60 m x 30 m around the ego vehicle, the
#: window of MapTR's nuScenes protocol and the default of every raster, GT extraction and plot
WINDOW: tuple[tuple[float, float], tuple[float, float]] = ((-30.0, 30.0), (-15.0, 15.0))

#: the default BEV cell size in metres: 1.2 m cells, a 50 x 25 raster over :data:`WINDOW` (what trains at
#: >= 10 samples/s on 2 CPU cores)
DEFAULT_RESOLUTION = 1.2


def _check_xy(xy: torch.Tensor, name: str) -> None:
    if not isinstance(xy, torch.Tensor):
        raise ValueError(f"{name} must be a torch.Tensor, got {type(xy).__name__}")
    if xy.ndim < 1 or xy.shape[-1] != 2:
        raise ValueError(f"{name} must have shape (..., 2), got {tuple(xy.shape)}")


@dataclass(frozen=True)
class BevGrid:
    """A metric BEV raster: hashable (usable as a cache key), immutable.

    Attributes:
        x_range: ``(x_min, x_max)`` metres along ego x (forward).
        y_range: ``(y_min, y_max)`` metres along ego y (left).
        resolution: nominal cell size in metres; ``shape`` rounds the extent / resolution, and the exact cell
            size is then ``cell_size`` (equal to ``resolution`` when it divides the extents).
    """

    x_range: tuple[float, float] = WINDOW[0]
    y_range: tuple[float, float] = WINDOW[1]
    resolution: float = DEFAULT_RESOLUTION

    def __post_init__(self) -> None:
        for field in ("x_range", "y_range"):
            value = getattr(self, field)
            try:
                lo, hi = (float(v) for v in value)
            except (TypeError, ValueError):
                raise ValueError(f"BevGrid: {field} must be a pair (min, max), got {value!r}") from None
            if not (math.isfinite(lo) and math.isfinite(hi)):
                raise ValueError(f"BevGrid: {field} must be finite, got ({lo}, {hi})")
            if not lo < hi:
                raise ValueError(f"BevGrid: {field} must have min < max, got ({lo}, {hi})")
            object.__setattr__(self, field, (lo, hi))
        try:
            res = float(self.resolution)
        except (TypeError, ValueError):
            raise ValueError(f"BevGrid: resolution must be a number, got {self.resolution!r}") from None
        if not (math.isfinite(res) and res > 0):
            raise ValueError(f"BevGrid: resolution must be positive and finite, got {res}")
        object.__setattr__(self, "resolution", res)
        hb, wb = self.shape
        if hb < 1 or wb < 1:
            raise ValueError(
                f"BevGrid: resolution {res} is larger than the window, shape would be ({hb}, {wb})"
            )

    # ------------------------------------------------------------------ geometry of the raster
    @property
    def shape(self) -> tuple[int, int]:
        """``(Hb, Wb)`` = (round(x extent / resolution), round(y extent / resolution))."""
        return (
            round((self.x_range[1] - self.x_range[0]) / self.resolution),
            round((self.y_range[1] - self.y_range[0]) / self.resolution),
        )

    @property
    def cell_size(self) -> tuple[float, float]:
        """Exact cell size ``(dx, dy)`` in metres (extent / shape)."""
        hb, wb = self.shape
        return (self.x_range[1] - self.x_range[0]) / hb, (self.y_range[1] - self.y_range[0]) / wb

    def extent(self) -> tuple[float, float, float, float]:
        """``(left, right, bottom, top)`` for ``matplotlib.imshow`` of a raster in (y, x) axes: (y_max, y_min,
        x_min, x_max)."""
        return self.y_range[1], self.y_range[0], self.x_range[0], self.x_range[1]

    def cell_centres(
        self, device: torch.device | str | None = None, dtype: torch.dtype | None = None
    ) -> torch.Tensor:
        """Metric centres ``(x, y)`` of every cell, (Hb, Wb, 2)."""
        hb, wb = self.shape
        dtype = dtype or torch.get_default_dtype()
        colrow = create_meshgrid(hb, wb, normalized_coordinates=False, device=device, dtype=dtype)[
            0
        ]  # (x=col, y=row)
        return self.cell_to_metric(colrow.flip(-1))

    # ------------------------------------------------------------------ conversions
    def metric_to_normalized(self, xy: torch.Tensor) -> torch.Tensor:
        """Metric ``(x, y)`` (..., 2) -> normalised ``(x_n, y_n)`` (..., 2), [0, 1] inside the window."""
        _check_xy(xy, "xy")
        (x0, x1), (y0, y1) = self.x_range, self.y_range
        return torch.stack([(xy[..., 0] - x0) / (x1 - x0), (xy[..., 1] - y0) / (y1 - y0)], dim=-1)

    def normalized_to_metric(self, xy_norm: torch.Tensor) -> torch.Tensor:
        """Normalised ``(x_n, y_n)`` (..., 2) -> metric ``(x, y)`` (..., 2)."""
        _check_xy(xy_norm, "xy_norm")
        (x0, x1), (y0, y1) = self.x_range, self.y_range
        return torch.stack([x0 + xy_norm[..., 0] * (x1 - x0), y0 + xy_norm[..., 1] * (y1 - y0)], dim=-1)

    def metric_to_cell(self, xy: torch.Tensor) -> torch.Tensor:
        """Metric ``(x, y)`` (..., 2) -> continuous cell ``(row, col)`` (..., 2); ``round`` gives the cell
        index."""
        _check_xy(xy, "xy")
        dx, dy = self.cell_size
        row = (self.x_range[1] - xy[..., 0]) / dx - 0.5
        col = (self.y_range[1] - xy[..., 1]) / dy - 0.5
        return torch.stack([row, col], dim=-1)

    def cell_to_metric(self, rowcol: torch.Tensor) -> torch.Tensor:
        """Cell ``(row, col)`` (..., 2), integer or fractional -> metric ``(x, y)`` (..., 2)."""
        _check_xy(rowcol, "rowcol")
        dx, dy = self.cell_size
        x = self.x_range[1] - (rowcol[..., 0] + 0.5) * dx
        y = self.y_range[1] - (rowcol[..., 1] + 0.5) * dy
        return torch.stack([x, y], dim=-1)

    def normalized_to_grid_sample(self, xy_norm: torch.Tensor) -> torch.Tensor:
        """Normalised ``(x_n, y_n)`` (..., 2) -> ``(gx, gy)`` (..., 2) for
        ``grid_sample(align_corners=False)``.

        On a (Hb, Wb) raster: ``gx = 1 - 2 y_n`` (columns run towards -y), ``gy = 1 - 2 x_n``
        (rows towards -x).
        """
        _check_xy(xy_norm, "xy_norm")
        return torch.stack([1.0 - 2.0 * xy_norm[..., 1], 1.0 - 2.0 * xy_norm[..., 0]], dim=-1)

    def grid_sample_to_normalized(self, g: torch.Tensor) -> torch.Tensor:
        """Inverse of :meth:`normalized_to_grid_sample`: ``(gx, gy)`` (..., 2) -> ``(x_n, y_n)`` (..., 2)."""
        _check_xy(g, "g")
        return torch.stack([(1.0 - g[..., 1]) / 2.0, (1.0 - g[..., 0]) / 2.0], dim=-1)

    def metric_to_grid_sample(self, xy: torch.Tensor) -> torch.Tensor:
        """Metric ``(x, y)`` (..., 2) -> ``(gx, gy)`` (..., 2) for ``grid_sample(align_corners=False)``."""
        return self.normalized_to_grid_sample(self.metric_to_normalized(xy))

    def contains(self, xy: torch.Tensor) -> torch.Tensor:
        """Whether metric points (..., 2) lie inside the window (bounds included), bool (...)."""
        _check_xy(xy, "xy")
        (x0, x1), (y0, y1) = self.x_range, self.y_range
        return (xy[..., 0] >= x0) & (xy[..., 0] <= x1) & (xy[..., 1] >= y0) & (xy[..., 1] <= y1)
