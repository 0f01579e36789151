"""Single-scale deformable attention (Deformable DETR) in pure PyTorch, on ``grid_sample``.

Each query looks at ``num_points`` locations per head around a reference location of a value raster
``(B, Cv, H, W)`` and returns the attention-weighted sum of the bilinearly sampled values. Offsets and weights
are predicted from the query (plus its positional embedding). Used by the map decoder (value = BEV features)
and reusable on any raster, e.g. a panorama of perspective-view features for G-PVR. :class:`MAEBlock` is the
pre-norm transformer block that refines G-PVR's queries.

Coordinates: reference locations are ``grid_sample`` coordinates ``(gx, gy)`` in [-1, 1] of the value raster,
``align_corners=False`` (``gx`` follows columns, ``gy`` rows; pixel ``u`` of a width-``W`` raster is
``(u + 0.5) / W * 2 - 1``). Offsets are predicted in value-raster pixels (one pixel = ``2 / W`` in ``gx``,
``2 / H`` in ``gy``). Samples outside the raster read zeros.
"""

from __future__ import annotations

import math
import warnings

import torch
import torch.nn.functional as F
from torch import nn

__all__ = ["DeformableAttention", "MAEBlock", "deformable_sample", "sampling_operator", "softmax_last"]


def softmax_last(x: torch.Tensor) -> torch.Tensor:
    """Softmax over the last dimension, written out (``exp(x - max) / sum``).

    Equal to ``x.softmax(-1)`` (to float rounding) and differentiable; on CPU it is several times faster for
    the short last dimensions of attention weights (K = 4..8 points), where ATen's softmax kernel is slow.

    Args:
        x: (..., K) logits.

    Returns:
        (..., K) probabilities summing to one along the last dimension.
    """
    e = (x - x.amax(-1, keepdim=True).detach()).exp()
    return e / e.sum(-1, keepdim=True)


def deformable_sample(value: torch.Tensor, locations: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """Weighted sum of bilinear samples per head: the core of deformable attention.

    Args:
        value: (B, M, D, H, W) per-head value rasters (M heads of D channels).
        locations: (B, Q, M, K, 2) ``grid_sample`` coordinates ``(gx, gy)`` (``align_corners=False``).
        weights: (B, Q, M, K) attention weights (typically a softmax over K).

    Returns:
        (B, Q, M * D): for every query the heads' weighted sums, heads concatenated.
    """
    b, m, d, h, w = value.shape
    _, q, _, k, _ = locations.shape
    # points before queries: the weighted sum then runs over a leading axis, with Q-long contiguous rows
    # (about 1.4x faster on CPU than reducing a K-long last axis)
    grid = locations.permute(0, 2, 3, 1, 4).reshape(b * m, k, q, 2)
    sampled = F.grid_sample(
        value.reshape(b * m, d, h, w),
        grid.to(value.dtype),
        mode="bilinear",
        padding_mode="zeros",
        align_corners=False,
    )  # (B*M, D, K, Q)
    attn = weights.permute(0, 2, 3, 1).reshape(b * m, 1, k, q).to(value.dtype)
    out = (sampled * attn).sum(2)  # (B*M, D, Q)
    return out.reshape(b, m * d, q).transpose(1, 2)


def sampling_operator(
    locations: torch.Tensor, weights: torch.Tensor, size: tuple[int, int] | torch.Size
) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`deformable_sample` of a fixed plan as one sparse linear map over the raster pixels it reads.

    Deformable sampling is linear in the values: every point reads its four bilinear taps (``grid_sample``,
    ``align_corners=False``, taps outside the raster read zero and are dropped) and the heads' weighted sums
    add them up. For a plan that is reused many times (queries that do not depend on the input), building
    that map once and applying it as a sparse product is cheaper than sampling again, and only the pixels
    some tap reads need values (e.g. a value projection). Not differentiable (built from detached copies).

    Args:
        locations: (B, Q, M, K, 2) ``grid_sample`` coordinates ``(gx, gy)`` in a raster of ``size``.
        weights: (B, Q, M, K) attention weights.
        size: ``(H, W)`` of the raster.

    Returns:
        ``(pixels, operator)``: pixels (P,) long, the sorted flat indices ``b * H * W + y * W + x`` of the
        P raster pixels read by some tap; operator (B * Q * M, M * P) sparse CSR, rows ``(b, q, m)``
        (row-major), columns ``(m, p)``. For per-head values ``v`` (M, P, D) of those pixels (head m's
        D channels of pixel ``pixels[p]``), ``(operator @ v.reshape(M * P, D)).reshape(B, Q, M * D)`` equals
        :func:`deformable_sample` of the full raster (to float rounding).
    """
    b, q, m, k, _ = locations.shape
    h, w = (int(s) for s in size)
    loc, wts = locations.detach(), weights.detach().to(locations.dtype)
    x = ((loc[..., 0] + 1.0) * w - 1.0) / 2.0  # pixel coordinates (align_corners=False)
    y = ((loc[..., 1] + 1.0) * h - 1.0) / 2.0
    x0, y0 = x.floor(), y.floor()
    fx, fy = x - x0, y - y0
    xs = torch.stack([x0, x0 + 1, x0, x0 + 1], -1)  # (B, Q, M, K, 4): the four taps
    ys = torch.stack([y0, y0, y0 + 1, y0 + 1], -1)
    tap = torch.stack([(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy], -1) * wts[..., None]
    inside = (xs >= 0) & (xs <= w - 1) & (ys >= 0) & (ys <= h - 1) & (tap != 0)
    bb = torch.arange(b, device=loc.device).reshape(b, 1, 1, 1, 1).expand_as(xs)
    row = torch.arange(b * q * m, device=loc.device).reshape(b, q, m, 1, 1).expand_as(xs)
    head = torch.arange(m, device=loc.device).reshape(1, 1, m, 1, 1).expand_as(xs)
    flat = bb * (h * w) + ys.long().clamp(0, h - 1) * w + xs.long().clamp(0, w - 1)
    flat, row, head, tap = flat[inside], row[inside], head[inside], tap[inside]
    pixels, column = torch.unique(flat, sorted=True, return_inverse=True)
    p = pixels.numel()
    index = torch.stack([row, head * p + column])
    with warnings.catch_warnings():  # "sparse CSR support is in beta": matrix @ dense is all we use
        warnings.simplefilter("ignore", UserWarning)
        coo = torch.sparse_coo_tensor(
            index, tap, (b * q * m, m * p), check_invariants=True
        ).coalesce()  # sums repeats
        return pixels, coo.to_sparse_csr()


class DeformableAttention(nn.Module):
    """Deformable attention of queries into one value raster (Deformable DETR, one level).

    ``forward(query, reference, value, query_pos=None) -> (B, Q, embed_dim)``; no residual, no norm (the
    caller adds them). Initialisation follows Deformable DETR: zero offset weights with the bias spreading
    each head's points along its own direction (1, 2, ... pixels out), uniform attention weights, Xavier
    projections.

    Args:
        embed_dim: query channels C (output channels too); divisible by ``num_heads``.
        num_heads: M heads.
        num_points: K sampling points per head.
        value_dim: channels Cv of the value raster (default ``embed_dim``); projected to C.
        offset_scale: multiplies the initial offset bias (pixels).
        project_value: apply a learned (Cv -> C) projection to the value raster; False: the value raster is
            used as it is (then Cv must equal C), e.g. when several layers share one projected raster.
    """

    def __init__(
        self,
        embed_dim: int,
        num_heads: int = 4,
        num_points: int = 4,
        value_dim: int | None = None,
        offset_scale: float = 1.0,
        project_value: bool = True,
    ) -> None:
        super().__init__()
        if embed_dim % num_heads != 0:
            raise ValueError(f"embed_dim ({embed_dim}) must be divisible by num_heads ({num_heads})")
        if num_points < 1:
            raise ValueError(f"num_points must be >= 1, got {num_points}")
        self.embed_dim, self.num_heads, self.num_points = embed_dim, num_heads, num_points
        self.value_dim = value_dim or embed_dim
        if not project_value and self.value_dim != embed_dim:
            raise ValueError(
                f"project_value=False needs value_dim == embed_dim, got {self.value_dim} and {embed_dim}"
            )
        self.offset_scale = float(offset_scale)
        self.sampling_offsets = nn.Linear(embed_dim, num_heads * num_points * 2)
        self.attention_weights = nn.Linear(embed_dim, num_heads * num_points)
        self.value_proj = nn.Linear(self.value_dim, embed_dim) if project_value else None
        self.output_proj = nn.Linear(embed_dim, embed_dim)
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """Deformable DETR's initialisation (see the class docstring)."""
        m, k = self.num_heads, self.num_points
        nn.init.zeros_(self.sampling_offsets.weight)
        theta = torch.arange(m, dtype=torch.float32) * (2.0 * math.pi / m)
        dirs = torch.stack([theta.cos(), theta.sin()], -1)
        dirs = dirs / dirs.abs().max(-1, keepdim=True).values  # (M, 2), on the unit square
        bias = (
            dirs[:, None, :] * torch.arange(1, k + 1, dtype=torch.float32)[None, :, None] * self.offset_scale
        )
        with torch.no_grad():
            self.sampling_offsets.bias.copy_(bias.reshape(-1))
        nn.init.zeros_(self.attention_weights.weight)
        nn.init.zeros_(self.attention_weights.bias)
        for lin in (self.value_proj, self.output_proj):
            if lin is None:
                continue
            nn.init.xavier_uniform_(lin.weight)
            nn.init.zeros_(lin.bias)

    def forward(
        self,
        query: torch.Tensor,
        reference: torch.Tensor,
        value: torch.Tensor,
        query_pos: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Attend from queries into the value raster.

        Args:
            query: (B, Q, C) query features, or (1, Q, C) shared by every sample (offsets and weights are then
                computed once).
            reference: (B | 1, Q, 2) one reference location per query, or (B | 1, Q, K, 2) one per sampling
                point (the offsets are added point-wise); ``grid_sample`` coordinates ``(gx, gy)`` in [-1, 1].
            value: (B, Cv, H, W) the raster to sample.
            query_pos: (B | 1, Q, C) positional embedding added to the query for offsets and weights, or None.

        Returns:
            (B, Q, C) attended features (after the output projection).
        """
        if value.ndim != 4 or value.shape[1] != self.value_dim:
            raise ValueError(f"value must have shape (B, {self.value_dim}, H, W), got {tuple(value.shape)}")
        b = value.shape[0]
        if query.ndim != 3 or query.shape[0] not in (1, b) or query.shape[-1] != self.embed_dim:
            raise ValueError(
                f"query must have shape ({b} or 1, Q, {self.embed_dim}), got {tuple(query.shape)}"
            )
        if reference.ndim not in (3, 4) or reference.shape[0] not in (1, b):
            raise ValueError(
                f"reference must have shape ({b} or 1, Q, 2) or ({b} or 1, Q, K, 2), got "
                f"{tuple(reference.shape)}"
            )
        locations, weights = self.sampling_plan(query, reference, value.shape[-2:], query_pos)
        return self.attend(value, locations, weights)

    def sampling_plan(
        self,
        query: torch.Tensor,
        reference: torch.Tensor,
        value_size: tuple[int, int] | torch.Size,
        query_pos: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Where each query samples and with which weights; depends on the queries only, not on the values.

        A caller whose queries do not depend on the input (G-PVR's learnt query map) can compute the plan once
        and reuse it with :meth:`attend` for every value raster of the same size.

        Args:
            query: (Bq, Q, C) query features.
            reference: (Bq | 1, Q, 2) or (Bq | 1, Q, K, 2) reference locations (``grid_sample`` coordinates).
            value_size: ``(H, W)`` of the value raster (offsets are in its pixels).
            query_pos: (Bq | 1, Q, C) positional embedding added to the query, or None.

        Returns:
            locations (Bq', Q, M, K, 2) ``grid_sample`` coordinates and weights (Bq', Q, M, K) (softmax over
            K), with Bq' the broadcast of the query's and the reference's batch sizes.
        """
        q = query.shape[1]
        m, k = self.num_heads, self.num_points
        if reference.ndim == 3 and reference.shape[1:] == (q, 2):
            ref = reference[:, :, None, None, :]
        elif reference.ndim == 4 and reference.shape[1:] == (q, k, 2):
            ref = reference[:, :, None, :, :]
        else:
            raise ValueError(
                f"reference must have shape (B, {q}, 2) or (B, {q}, {k}, 2), got {tuple(reference.shape)}"
            )
        h, w = (int(s) for s in value_size)
        qp = query if query_pos is None else query + query_pos
        bq = qp.shape[0]
        offsets = self.sampling_offsets(qp).reshape(bq, q, m, k, 2)
        weights = softmax_last(self.attention_weights(qp).reshape(bq, q, m, k))
        pixel = offsets.new_tensor([2.0 / w, 2.0 / h])
        locations = ref.to(offsets.dtype) + offsets * pixel
        batch = max(locations.shape[0], weights.shape[0])
        return locations.expand(batch, -1, -1, -1, -1), weights.expand(batch, -1, -1, -1)

    def attend(self, value: torch.Tensor, locations: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
        """Project the value raster, sample it with a plan (:meth:`sampling_plan`) and project the result.

        Args:
            value: (B, Cv, H, W) the raster to sample.
            locations: (B | 1, Q, M, K, 2) ``grid_sample`` coordinates (``align_corners=False``).
            weights: (B | 1, Q, M, K) attention weights.

        Returns:
            (B, Q, C) attended features (after the output projection).
        """
        b, _, h, w = value.shape
        m = self.num_heads
        if self.value_proj is not None:
            value = self.value_proj(value.flatten(2).transpose(1, 2)).transpose(1, 2)  # (B, C, H*W)
        v = value.reshape(b, m, self.embed_dim // m, h, w)
        q, k = locations.shape[1], locations.shape[3]
        locations = locations.expand(b, q, m, k, 2)
        weights = weights.expand(b, q, m, k)
        return self.output_proj(deformable_sample(v, locations, weights))

    def attend_pixels(self, values: torch.Tensor, operator: torch.Tensor, batch: int) -> torch.Tensor:
        """:meth:`attend` of a fixed plan, from the raster pixels it reads only (:func:`sampling_operator`).

        Args:
            values: (P, Cv) the raster's values at the operator's pixels (in its ``pixels`` order).
            operator: (B * Q * M, M * P) sparse operator of :func:`sampling_operator`.
            batch: B.

        Returns:
            (B, Q, C), equal to :meth:`attend` of the whole raster with that plan (to float rounding).
        """
        m, d = self.num_heads, self.embed_dim // self.num_heads
        p = values.shape[0]
        if values.ndim != 2 or values.shape[1] != self.value_dim or operator.shape[1] != m * p:
            raise ValueError(
                f"attend_pixels: values must have shape ({operator.shape[1] // m}, {self.value_dim}), "
                f"got {tuple(values.shape)}"
            )
        v = values if self.value_proj is None else self.value_proj(values)  # (P, C)
        v = v.reshape(p, m, d).transpose(0, 1).reshape(m * p, d)
        with torch.autocast(v.device.type, enabled=False):  # a sparse product in the operator's dtype
            out = (operator @ v.to(operator.dtype)).to(v.dtype)  # (B * Q * M, D), rows (b, q, m)
        return self.output_proj(out.reshape(batch, -1, m * d))

    def extra_repr(self) -> str:
        return (
            f"embed_dim={self.embed_dim}, value_dim={self.value_dim}, heads={self.num_heads}, "
            f"points={self.num_points}"
        )


class MAEBlock(nn.Module):
    """Pre-norm transformer block (MAE / ViT): ``x + SelfAttn(LN(x))``, then ``x + MLP(LN(x))``.

    Multi-head self-attention through :func:`torch.nn.functional.scaled_dot_product_attention` (no mask),
    GELU MLP of ``mlp_ratio * dim`` hidden units.

    Args:
        dim: C, token channels (divisible by ``num_heads``).
        num_heads: heads.
        mlp_ratio: hidden width of the MLP, times C.
        dropout: dropout on the attention weights and after each residual branch (training only).

    ``forward(x (B, L, C)) -> (B, L, C)``.
    """

    def __init__(self, dim: int, num_heads: int = 4, mlp_ratio: float = 2.0, dropout: float = 0.0) -> None:
        super().__init__()
        if dim % num_heads != 0:
            raise ValueError(f"MAEBlock: dim ({dim}) must be divisible by num_heads ({num_heads})")
        self.num_heads, self.dropout = int(num_heads), float(dropout)
        self.norm1 = nn.LayerNorm(dim)
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)
        self.norm2 = nn.LayerNorm(dim)
        hidden = max(1, int(dim * mlp_ratio))
        self.mlp = nn.Sequential(nn.Linear(dim, hidden), nn.GELU(), nn.Linear(hidden, dim))
        self.drop = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, n, c = x.shape
        qkv = (
            self.qkv(self.norm1(x))
            .reshape(b, n, 3, self.num_heads, c // self.num_heads)
            .permute(2, 0, 3, 1, 4)
        )
        attn = F.scaled_dot_product_attention(
            qkv[0], qkv[1], qkv[2], dropout_p=self.dropout if self.training else 0.0
        )
        x = x + self.drop(self.proj(attn.transpose(1, 2).reshape(b, n, c)))
        return x + self.drop(self.mlp(self.norm2(x)))
