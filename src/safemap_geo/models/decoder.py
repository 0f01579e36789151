"""MapTR's hierarchical-query map decoder with decoupled self-attention and deformable BEV cross-attention.

Queries: ``num_vec`` instance embeddings + ``num_pts`` point embeddings, broadcast-added (MapTR's
hierarchical queries), so query ``(i, j)`` is point ``j`` of instance ``i``; each embedding carries a
positional half and a content half. Self-attention is **decoupled** (as MapTRv2's): attention across
instances, then within an instance (over its ``num_pts`` points), instead of MapTR's full attention over all
``num_vec * num_pts`` queries: O(V P (V + P)) instead of O((V P)^2). Across instances either per point index
(MapTRv2, ``inter_attention="points"``) or between instance tokens, the mean of each instance's point
queries (``"mean"``, the default: V tokens instead of V * P, so its projections cost 1/P as much).

Reference points are map-normalised ``(x_n, y_n)`` in (0, 1): initially ``sigmoid(Linear(query_pos))``;
every layer predicts a delta in inverse-sigmoid space, ``points_l = sigmoid(logit(ref_l) + delta_l)``, and
``ref_{l+1} = points_l.detach()`` (Deformable DETR's box refinement). The instance class comes from the mean
of the instance's point features. Every layer has its own heads (outputs of all layers are supervised).
Cross-attention reads one value raster, the BEV after a 1x1 projection shared by all layers (Deformable
DETR projects per layer; sharing saves most of the cross-attention cost on a 100 x 50 BEV).
"""

from __future__ import annotations

import math

import torch
from torch import nn

from safemap_geo.geometry import BevGrid
from safemap_geo.models.attention import DeformableAttention
from safemap_geo.models.one_to_many import group_mask

__all__ = ["DecoupledSelfAttention", "MapDecoder", "MapDecoderLayer", "inverse_sigmoid"]


def inverse_sigmoid(x: torch.Tensor, eps: float = 1e-5) -> torch.Tensor:
    """logit(x) with x clamped to [eps, 1 - eps] (any shape)."""
    x = x.clamp(eps, 1 - eps)
    return torch.log(x / (1 - x))


class DecoupledSelfAttention(nn.Module):
    """Inter-instance then intra-instance self-attention on (B, V, P, C) queries, each post-norm residual.

    Inter-instance attention, ``inter="points"`` (MapTRv2): for every point index, attention over the V
    instances' queries of that index (B * P sequences of V tokens). ``inter="mean"`` (cheaper, the default):
    attention over the V instance tokens (the mean of each instance's point queries, B sequences of V
    tokens), the update added to every point of the instance. Intra-instance attention: over the P points of
    each instance (B * V sequences of P tokens).

    ``forward(x (B, V, P, C), pos (B | 1, V, P, C), inter_mask=None) -> (B, V, P, C)``; ``pos`` is added to
    queries and keys; ``inter_mask`` (V, V) bool, True where instance i may not attend to instance j (the
    query groups of one-to-many training).
    """

    def __init__(self, d_model: int, num_heads: int, dropout: float = 0.0, inter: str = "mean") -> None:
        super().__init__()
        if inter not in ("mean", "points"):
            raise ValueError(f"inter must be 'mean' or 'points', got {inter!r}")
        self.inter_mode = inter
        self.inter = nn.MultiheadAttention(d_model, num_heads, dropout=dropout, batch_first=True)
        self.intra = nn.MultiheadAttention(d_model, num_heads, dropout=dropout, batch_first=True)
        self.norm_inter, self.norm_intra = nn.LayerNorm(d_model), nn.LayerNorm(d_model)

    def forward(
        self, x: torch.Tensor, pos: torch.Tensor, inter_mask: torch.Tensor | None = None
    ) -> torch.Tensor:
        b, v, p, c = x.shape
        pos = pos.expand(b, v, p, c)
        if self.inter_mode == "mean":
            t, tp = x.mean(2), (x + pos).mean(2)  # (B, V, C)
            upd = self.inter(tp, tp, t, need_weights=False, attn_mask=inter_mask)[0]
            x = self.norm_inter(x + upd[:, :, None])
        else:
            t = x.transpose(1, 2).reshape(b * p, v, c)
            tp = t + pos.transpose(1, 2).reshape(b * p, v, c)
            t = self.norm_inter(t + self.inter(tp, tp, t, need_weights=False, attn_mask=inter_mask)[0])
            x = t.reshape(b, p, v, c).transpose(1, 2)
        t = x.reshape(b * v, p, c)
        tp = (x + pos).reshape(b * v, p, c)
        t = self.norm_intra(t + self.intra(tp, tp, t, need_weights=False)[0])
        return t.reshape(b, v, p, c)


class MapDecoderLayer(nn.Module):
    """Decoupled self-attention, deformable cross-attention into the BEV, FFN; post-norm (DETR).

    ``forward(x, pos, ref_grid, value)`` with ``x`` (B, V, P, C), ``pos`` (B | 1, V, P, C), ``ref_grid``
    (B, V*P, 2) grid_sample coords and ``value`` (B, C, Hb, Wb); the value raster is the BEV already projected
    to C channels (one projection shared by all layers).
    """

    def __init__(
        self,
        d_model: int,
        num_heads: int,
        num_points: int,
        ffn_dim: int,
        dropout: float = 0.0,
        inter: str = "mean",
    ) -> None:
        super().__init__()
        self.self_attn = DecoupledSelfAttention(d_model, num_heads, dropout, inter)
        self.cross_attn = DeformableAttention(d_model, num_heads, num_points, project_value=False)
        self.norm_cross, self.norm_ffn = nn.LayerNorm(d_model), nn.LayerNorm(d_model)
        self.ffn = nn.Sequential(
            nn.Linear(d_model, ffn_dim),
            nn.ReLU(inplace=True),
            nn.Dropout(dropout),
            nn.Linear(ffn_dim, d_model),
        )
        self.dropout = nn.Dropout(dropout)

    def forward(
        self,
        x: torch.Tensor,
        pos: torch.Tensor,
        ref_grid: torch.Tensor,
        value: torch.Tensor,
        inter_mask: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """``x`` may have batch 1 (queries shared by every sample, as before the first layer); the result has
        B. ``inter_mask``: see :class:`DecoupledSelfAttention`."""
        bx, v, p, c = x.shape
        b = value.shape[0]
        x = self.self_attn(x, pos, inter_mask)
        q = x.reshape(bx, v * p, c)
        q = self.norm_cross(q + self.dropout(self.cross_attn(q, ref_grid, value, pos.reshape(-1, v * p, c))))
        q = self.norm_ffn(q + self.dropout(self.ffn(q)))
        return q.reshape(b, v, p, c)


def _mlp(d: int, out: int, norm: bool, hidden_layers: int = 2) -> nn.Sequential:
    layers: list[nn.Module] = []
    for _ in range(hidden_layers):
        layers += [nn.Linear(d, d)] + ([nn.LayerNorm(d)] if norm else []) + [nn.ReLU(inplace=True)]
    return nn.Sequential(*layers, nn.Linear(d, out))


class MapDecoder(nn.Module):
    """Hierarchical queries -> per-layer (class logits, normalised points) from a BEV raster.

    Args:
        grid: map window (reference points -> ``grid_sample`` coordinates of the BEV raster).
        num_classes: C.
        num_vec: V instance queries.
        num_pts: P points per instance.
        d_model: query channels.
        num_layers: decoder layers L.
        num_heads: attention heads (self and cross).
        num_points: deformable sampling points per head.
        ffn_dim: FFN hidden channels.
        bev_channels: Cb of the BEV raster.
        dropout: in attention and FFN.
        inter_attention: ``"mean"`` | ``"points"``, see :class:`DecoupledSelfAttention`.
        prior_prob: initial class probability (class-head bias = -log((1 - p) / p)).
        num_extra: E extra one-to-many queries (:mod:`~safemap_geo.models.one_to_many`), run in training
            only, in their own attention group.

    ``forward(bev (B, Cb, Hb, Wb)) -> list`` of L dicts ``{"pred_logits": (B, V, C), "pred_points":
    (B, V, P, 2)}`` (points normalised (x_n, y_n) in (0, 1)), first layer first. In training with
    ``num_extra > 0`` every dict also has ``"one2many": {"pred_logits": (B, E, C), "pred_points":
    (B, E, P, 2)}``.
    """

    def __init__(
        self,
        grid: BevGrid,
        num_classes: int = 3,
        num_vec: int = 50,
        num_pts: int = 20,
        d_model: int = 128,
        num_layers: int = 3,
        num_heads: int = 4,
        num_points: int = 4,
        ffn_dim: int = 256,
        bev_channels: int = 128,
        dropout: float = 0.0,
        inter_attention: str = "mean",
        prior_prob: float = 0.01,
        num_extra: int = 0,
    ) -> None:
        super().__init__()
        self.grid = grid
        self.num_classes, self.num_vec, self.num_pts, self.d_model = num_classes, num_vec, num_pts, d_model
        self.num_extra = int(num_extra)
        self.instance_embedding = nn.Embedding(num_vec, 2 * d_model)
        # a table of its own: the one-to-one queries (and the exported graph) are a plain decoder's
        self.extra_embedding = nn.Embedding(self.num_extra, 2 * d_model) if self.num_extra > 0 else None
        self.pts_embedding = nn.Embedding(num_pts, 2 * d_model)
        self.reference = nn.Linear(d_model, 2)
        self.value_proj = nn.Conv2d(bev_channels, d_model, 1)
        self.layers = nn.ModuleList(
            [
                MapDecoderLayer(d_model, num_heads, num_points, ffn_dim, dropout, inter_attention)
                for _ in range(num_layers)
            ]
        )
        self.cls_heads = nn.ModuleList([_mlp(d_model, num_classes, norm=True) for _ in range(num_layers)])
        self.reg_heads = nn.ModuleList(
            [_mlp(d_model, 2, norm=False, hidden_layers=1) for _ in range(num_layers)]
        )
        bias = -math.log((1 - prior_prob) / prior_prob)
        for head in self.cls_heads:
            nn.init.constant_(head[-1].bias, bias)
        for head in self.reg_heads:
            nn.init.zeros_(head[-1].weight)
            nn.init.zeros_(head[-1].bias)
        nn.init.xavier_uniform_(self.reference.weight)
        nn.init.zeros_(self.reference.bias)

    def queries(self, extra: bool = False) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(query (1, V, P, C), pos (1, V, P, C), ref (1, V, P, 2))`` before the first layer (shared by all
        samples); with ``extra`` the E one-to-many queries follow the V one-to-one ones (V + E rows)."""
        instances = self.instance_embedding.weight
        if extra:
            instances = torch.cat([instances, self.extra_embedding.weight])
        emb = instances[:, None] + self.pts_embedding.weight[None]  # (V, P, 2C)
        pos, query = emb[None].split(self.d_model, dim=-1)
        return query, pos, self.reference(pos).sigmoid()

    def forward(self, bev: torch.Tensor) -> list[dict[str, torch.Tensor]]:
        # Until the first cross-attention the queries are the same for every sample: the first layer's
        # self-attention, sampling offsets and weights run once (batch 1) and broadcast.
        extra = self.training and self.extra_embedding is not None
        x, pos, ref = self.queries(extra)
        mask = group_mask(self.num_vec, self.num_extra, bev.device) if extra else None
        value = self.value_proj(bev)
        outputs = []
        for layer, cls_head, reg_head in zip(self.layers, self.cls_heads, self.reg_heads):
            ref_grid = self.grid.normalized_to_grid_sample(ref).reshape(ref.shape[0], -1, 2)
            x = layer(x, pos, ref_grid, value, mask)
            points = (inverse_sigmoid(ref) + reg_head(x)).sigmoid()
            logits = cls_head(x.mean(2))
            ref = points.detach()
            out = {"pred_logits": logits, "pred_points": points}
            if extra:  # split in training only: in evaluation the graph is that of a decoder without extras
                v = self.num_vec
                out = {
                    "pred_logits": logits[:, :v],
                    "pred_points": points[:, :v],
                    "one2many": {"pred_logits": logits[:, v:], "pred_points": points[:, v:]},
                }
            outputs.append(out)
        return outputs
