"""How reconstructed views enter the BEV beside the observed ones (SafeMap's ``gpvr.lift``).

A reconstructed view is not evidence of the same kind as an observed one. The lift keeps them apart: the
observed views are lifted on their own (the masked mean over the available cameras) and the reconstructed
views on their own (the G-PVR output at the missing slots), and the two rasters are combined per BEV cell:

- ``"mean"``: no distinction. Every view is lifted as if observed (one masked mean over all N slots) and the
  coverage channel counts the reconstructed views as observed;
- ``"observed"``: observed only where observed. A cell that an available camera sees takes the observed
  lift; a cell that only a reconstructed view reaches takes the reconstruction;
- ``"gate"``: a learned per-cell gate ``g = sigmoid(conv1x1([obs, rec, obs coverage, rec coverage]))`` where
  both reach the cell, ``g * obs + (1 - g) * rec``; elsewhere whichever reaches it. The gate starts at 1/2
  (zero weights): at its start it is the 50/50 mean of one observed and one reconstructed view.

With ``"observed"`` and ``"gate"`` the BEV encoder is told the three states of a cell: the coverage channel
counts the observed samples only, and the reconstructed samples enter through their own learned channel
(``rec_coverage``, a 1x1 input of the encoder's reduction, zero at the start). A cell reached by neither is
empty in both.

Shapes: lifted rasters (B, C, Hb, Wb), counts (B, Hb, Wb) (samples per cell, over the pillar heights).
"""

from __future__ import annotations

import torch
from torch import nn

__all__ = ["LIFT_MODES", "EvidenceLift", "combine_evidence"]

LIFT_MODES = ("mean", "observed", "gate")


def combine_evidence(
    observed: torch.Tensor,
    observed_count: torch.Tensor,
    reconstructed: torch.Tensor,
    reconstructed_count: torch.Tensor,
    gate: torch.Tensor | None = None,
) -> torch.Tensor:
    """One raster (B, C, Hb, Wb) from the observed and the reconstructed lifts.

    Args:
        observed, reconstructed: (B, C, Hb, Wb), zero where their count is zero (the lifter's masked means).
        observed_count, reconstructed_count: (B, Hb, Wb), samples per cell.
        gate: (B, 1, Hb, Wb) in [0, 1], the observed share where both reach a cell; None: the observed lift
            wherever an observed view reaches the cell ("observed only where observed").

    Raises:
        ValueError: shapes that do not agree.
    """
    if observed.shape != reconstructed.shape or observed.ndim != 4:
        raise ValueError(
            f"observed and reconstructed must be (B, C, Hb, Wb) alike, got {tuple(observed.shape)} "
            f"and {tuple(reconstructed.shape)}"
        )
    b, _, hb, wb = observed.shape
    for name, count in (("observed_count", observed_count), ("reconstructed_count", reconstructed_count)):
        if tuple(count.shape) != (b, hb, wb):
            raise ValueError(f"{name} must be {(b, hb, wb)}, got {tuple(count.shape)}")
    seen = (observed_count > 0)[:, None]
    if gate is None:
        return torch.where(seen, observed, reconstructed)
    if tuple(gate.shape) != (b, 1, hb, wb):
        raise ValueError(f"gate must be {(b, 1, hb, wb)}, got {tuple(gate.shape)}")
    both = seen & (reconstructed_count > 0)[:, None]
    return torch.where(both, gate * observed + (1 - gate) * reconstructed, observed + reconstructed)


class EvidenceLift(nn.Module):
    """The learned parts of ``gpvr.lift`` (module docstring) for rasters of ``channels`` channels.

    ``forward(observed, observed_count, reconstructed, reconstructed_count, inv_heights) -> raster
    (B, C, Hb, Wb)``: the combined raster plus the reconstructed-coverage term, for the BEV encoder's
    ``encode(raster, observed_count)``; ``inv_heights`` scales counts to coverage as the encoder does.
    """

    def __init__(self, mode: str, channels: int) -> None:
        super().__init__()
        if mode not in LIFT_MODES[1:]:
            raise ValueError(f"EvidenceLift: mode must be one of {list(LIFT_MODES[1:])}, got {mode!r}")
        self.mode = mode
        self.rec_coverage = nn.Parameter(torch.zeros(channels))
        self.gate = nn.Conv2d(2 * channels + 2, 1, 1) if mode == "gate" else None
        if self.gate is not None:
            nn.init.zeros_(self.gate.weight)
            nn.init.zeros_(self.gate.bias)

    def forward(
        self,
        observed: torch.Tensor,
        observed_count: torch.Tensor,
        reconstructed: torch.Tensor,
        reconstructed_count: torch.Tensor,
        inv_heights: float,
    ) -> torch.Tensor:
        obs_cov = (observed_count * inv_heights)[:, None].to(observed)
        rec_cov = (reconstructed_count * inv_heights)[:, None].to(observed)
        gate = None
        if self.gate is not None:
            gate = torch.sigmoid(self.gate(torch.cat([observed, reconstructed, obs_cov, rec_cov], 1)))
        raster = combine_evidence(observed, observed_count, reconstructed, reconstructed_count, gate)
        return raster + self.rec_coverage[None, :, None, None] * rec_cov

    def extra_repr(self) -> str:
        return f"mode={self.mode!r}"
