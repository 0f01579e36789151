"""Hungarian matching of predicted map vectors to GT vectors with permutation-equivalent point costs
(MapTR)."""

from __future__ import annotations

import torch
from scipy.optimize import linear_sum_assignment
from torch import nn

__all__ = ["HungarianMatcher", "focal_class_cost", "ordered_points_cost"]


def focal_class_cost(
    logits: torch.Tensor, labels: torch.Tensor, alpha: float = 0.25, gamma: float = 2.0
) -> torch.Tensor:
    """Focal classification cost (Deformable DETR): (Q, K) for logits (Q, C) and GT labels (K,) long."""
    prob = logits.sigmoid()
    neg = (1 - alpha) * prob.pow(gamma) * -(1 - prob + 1e-8).log()
    pos = alpha * (1 - prob).pow(gamma) * -(prob + 1e-8).log()
    return (pos - neg)[:, labels]


def ordered_points_cost(
    points: torch.Tensor, perms: torch.Tensor, perm_valid: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Ordered point L1 cost minimised over each GT's permutations.

    Args:
        points: (Q, P, 2) predicted points, normalised.
        perms: (K, S, P, 2) GT permutations, normalised.
        perm_valid: (K, S) bool.

    Returns:
        ``(cost (Q, K), best (Q, K) long)``: cost = mean over points of |pred - perm| summed over (x, y), for
        the best valid permutation ``best``.
    """
    q, p, _ = points.shape
    k, s = perm_valid.shape
    cost = torch.cdist(points.reshape(q, p * 2), perms.reshape(k * s, p * 2).to(points.dtype), p=1) / p
    cost = cost.reshape(q, k, s).masked_fill(~perm_valid[None], float("inf"))
    best_cost, best = cost.min(-1)
    return best_cost, best


class HungarianMatcher(nn.Module):
    """One-to-one assignment of queries to GT vectors, per sample: ``cost_class * focal + cost_pts * L1``.

    ``forward(pred_logits (B, Q, C), pred_points (B, Q, P, 2), targets)`` with ``targets`` the dicts of
    :func:`build_targets` (``labels``, ``perms``, ``perm_valid``) returns, per sample, a tuple of long
    tensors ``(query_idx (M,), gt_idx (M,), perm_idx (M,))``, M = min(Q, K), sorted by ``gt_idx``:
    query ``query_idx[j]`` predicts GT ``gt_idx[j]`` read in permutation ``perm_idx[j]``.
    """

    def __init__(
        self, cost_class: float = 2.0, cost_pts: float = 5.0, alpha: float = 0.25, gamma: float = 2.0
    ) -> None:
        super().__init__()
        self.cost_class, self.cost_pts, self.alpha, self.gamma = cost_class, cost_pts, alpha, gamma

    @torch.no_grad()
    def forward(
        self, pred_logits: torch.Tensor, pred_points: torch.Tensor, targets: list[dict[str, torch.Tensor]]
    ) -> list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]]:
        out = []
        for b, t in enumerate(targets):
            k = t["labels"].numel()
            empty = torch.zeros(0, dtype=torch.long, device=pred_logits.device)
            if k == 0:
                out.append((empty, empty, empty))
                continue
            c_cls = focal_class_cost(pred_logits[b].float(), t["labels"], self.alpha, self.gamma)
            c_pts, best = ordered_points_cost(pred_points[b].float(), t["perms"], t["perm_valid"])
            cost = self.cost_class * c_cls + self.cost_pts * c_pts
            rows, cols = linear_sum_assignment(cost.cpu().numpy())
            rows_t = torch.as_tensor(rows, dtype=torch.long, device=pred_logits.device)
            cols_t = torch.as_tensor(cols, dtype=torch.long, device=pred_logits.device)
            order = cols_t.argsort()
            rows_t, cols_t = rows_t[order], cols_t[order]
            out.append((rows_t, cols_t, best[rows_t, cols_t]))
        return out

    def extra_repr(self) -> str:
        return (
            f"cost_class={self.cost_class}, cost_pts={self.cost_pts}, alpha={self.alpha}, gamma={self.gamma}"
        )
