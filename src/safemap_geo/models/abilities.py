"""What a map model can do beyond ``forward(images, view_mask)``, declared by the model itself.

Evaluation reads :func:`abilities_of` and never probes a model for methods: a model class states once what
it offers, and a model that states nothing (a user's own ``nn.Module``) is run through ``forward`` alone.
"""

from __future__ import annotations

from dataclasses import dataclass

from torch import nn

__all__ = ["PLAIN", "Abilities", "abilities_of"]


@dataclass(frozen=True)
class Abilities:
    """A model's declared abilities.

    Attributes:
        shared_features: it has ``validate(images)``, ``extract_pv(images)`` and
            ``forward_pv(pv, view_mask)``, so one feature extraction serves every condition that only drops
            views.
        previous_frame: the previous key frame it reads (1: t-1, 4: t-4) through ``previous_frame`` and
            ``previous_view_mask``; 0: a single-frame model.
        reconstructs_views: G-PVR rebuilds the missing views' features (``reconstruct``); such a model can be
            run without it (``disable_reconstruction``).
        reads_missing_views: ``forward_pv`` reads the slots of the views marked missing (a feature-swap
            oracle, :mod:`~safemap_geo.models.gpvr_swap`): a caller from shared features passes the
            complete images' features there, not those of blank images.
    """

    shared_features: bool = False
    previous_frame: int = 0
    reconstructs_views: bool = False
    reads_missing_views: bool = False

    def __post_init__(self) -> None:
        if isinstance(self.previous_frame, bool) or int(self.previous_frame) < 0:
            raise ValueError(f"Abilities.previous_frame must be an integer >= 0, got {self.previous_frame!r}")


#: the abilities of a model that declares none: ``forward`` only
PLAIN = Abilities()


def abilities_of(model: nn.Module) -> Abilities:
    """``model.abilities`` when the model declares them, else :data:`PLAIN`."""
    declared = getattr(model, "abilities", PLAIN)
    if not isinstance(declared, Abilities):
        raise ValueError(
            f"{type(model).__name__}.abilities must be an Abilities, got {type(declared).__name__}"
        )
    return declared
