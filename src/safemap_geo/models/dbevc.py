"""D-BEVC: distillation-based BEV correction (SafeMap).

The BEV features of the incomplete views (the student) are pulled towards those of the complete views (the
teacher, detached): ``L_cor = distance(bev_student, bev_teacher.detach())``.

Distances (all reduce to one scalar, a mean over samples and cells):

- ``mse`` (default, the paper's best): mean squared difference over every element;
- ``l1``: mean absolute difference over every element;
- ``kl``: per BEV cell, the channel vectors are turned into distributions by a softmax over the C channels
  (temperature ``tau``), and ``KL(p_teacher || p_student) = sum_c p_t (log p_t - log p_s)`` is averaged over
  cells and multiplied by ``tau^2`` (Hinton's scaling keeps the gradient size independent of ``tau``). The
  paper found KL worst; it is here for the ablation.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

__all__ = ["DBEVC", "bev_distance", "DISTANCES"]

DISTANCES = ("mse", "l1", "kl")


def bev_distance(
    student: torch.Tensor,
    teacher: torch.Tensor,
    distance: str = "mse",
    tau: float = 1.0,
    sample_weight: torch.Tensor | None = None,
) -> torch.Tensor:
    """Distance between student and teacher BEV features; the teacher is detached.

    Args:
        student: (B, C, Hb, Wb) BEV features from the incomplete views (gradients flow).
        teacher: (B, C, Hb, Wb) BEV features from the complete views (no gradient).
        distance: ``mse``, ``l1`` or ``kl`` (module docstring).
        tau: softmax temperature of ``kl``.
        sample_weight: (B,) non-negative weights of the samples (e.g. 1 where a view is missing, 0 elsewhere);
            the result is the weighted mean of the per-sample distances (0 when all weights are 0).

    Returns:
        scalar tensor.
    """
    if distance not in DISTANCES:
        raise ValueError(f"bev_distance: unknown distance {distance!r}; choose one of {list(DISTANCES)}")
    if not isinstance(student, torch.Tensor) or student.ndim != 4:
        raise ValueError(
            f"bev_distance: student must have shape (B, C, Hb, Wb), got {getattr(student, 'shape', student)}"
        )
    if not isinstance(teacher, torch.Tensor) or teacher.shape != student.shape:
        raise ValueError(
            f"bev_distance: teacher must have the student's shape {tuple(student.shape)}, "
            f"got {tuple(getattr(teacher, 'shape', ()))}"
        )
    if not float(tau) > 0:
        raise ValueError(f"bev_distance: tau must be positive, got {tau}")
    target = teacher.detach()
    if distance == "mse":
        per = (student - target).pow(2).flatten(1).mean(1)
    elif distance == "l1":
        per = (student - target).abs().flatten(1).mean(1)
    else:
        log_s = F.log_softmax(student / tau, dim=1)
        log_t = F.log_softmax(target / tau, dim=1)
        per = (log_t.exp() * (log_t - log_s)).sum(1).flatten(1).mean(1) * (tau * tau)
    if sample_weight is None:
        return per.mean()
    if sample_weight.shape != per.shape:
        raise ValueError(
            f"bev_distance: sample_weight must have shape ({per.shape[0]},), got {tuple(sample_weight.shape)}"
        )
    wts = sample_weight.to(per.dtype)
    return (per * wts).sum() / wts.sum().clamp(min=1e-12)


class DBEVC(nn.Module):
    """``weight * bev_distance(student, teacher, distance)`` as a module (no parameters).

    Args:
        distance: ``mse`` (default), ``l1`` or ``kl``.
        weight: loss weight (the paper's 5).
        tau: softmax temperature for ``kl``.
    """

    def __init__(self, distance: str = "mse", weight: float = 5.0, tau: float = 1.0) -> None:
        super().__init__()
        if distance not in DISTANCES:
            raise ValueError(f"DBEVC: unknown distance {distance!r}; choose one of {list(DISTANCES)}")
        if not float(weight) >= 0:
            raise ValueError(f"DBEVC: weight must be >= 0, got {weight}")
        if not float(tau) > 0:
            raise ValueError(f"DBEVC: tau must be positive, got {tau}")
        self.distance, self.weight, self.tau = distance, float(weight), float(tau)

    def forward(
        self, student: torch.Tensor, teacher: torch.Tensor, sample_weight: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Weighted loss (scalar); shapes as in :func:`bev_distance`."""
        return self.weight * bev_distance(student, teacher, self.distance, self.tau, sample_weight)

    def extra_repr(self) -> str:
        return f"distance={self.distance}, weight={self.weight}, tau={self.tau}"
