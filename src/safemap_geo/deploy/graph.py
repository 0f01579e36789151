"""An exportable inference graph of MapTRLite and SafeMap: static shapes, no sparse tensors, the mask an
input.

The eager models are built for training speed on CPU: the pillar lifting is a sparse matrix product and
G-PVR picks the missing cameras and their panorama layouts in Python from the view mask. Neither goes into
an ONNX graph. :class:`MapExportGraph` computes the same function with dense, shape-static operations so that
the view mask is a graph input (any camera may be missing in any sample, without a re-export):

- lifting (:class:`DenseLifter`): every BEV cell's bilinear taps (the rows of the lifter's sparse tap
  matrices) as a padded table of pixel rows and weights, ``(Hb * Wb, Z, R)`` for ``R`` taps at most per
  cell and height, read by one gather of channels-last feature rows; the missing views are zeroed and the
  per-cell count of available samples is ``mask @ visible``, as in
  :class:`~safemap_geo.models.bev_encoder.SparseLifter`;
- G-PVR (:class:`DenseGPVR`): the inference plan of every (missing camera, available set) layout
  (:meth:`~safemap_geo.models.gpvr.GPVR.layout_plan`, query-only, so it is a constant of the trained model)
  stacked into a bank of padded taps; in the graph the mask's bit code and each missing camera pick the row of
  the bank, the taps gather the value-projected PV pixels and the learnt blocks run on the result. The
  ``max_missing`` lowest-index missing cameras of each sample are reconstructed (``TopK``), so the graph does
  ``max_missing`` reconstructions per sample whatever the mask; a mask with more missing views than that is
  refused by the runner (:mod:`safemap_geo.deploy.onnx`), not silently mis-served. The reconstruction enters
  the BEV as SafeMap's ``gpvr.lift`` says (:meth:`MapExportGraph.lift_reconstruction`): lifted as if observed
  (``mean``), or lifted apart from the observed views by the same dense lifter and combined by the model's
  evidence module (``observed``, ``gate``).

Inputs are the graph's named inputs :data:`INPUT_NAMES` (images (B, N, 3, H, W) float in [0, 1], view mask
(B, N) bool); a per-sample calibration input would be one more named input here (``forward`` takes the
inputs in that order). Outputs :data:`OUTPUT_NAMES`: the last decoder layer's class logits (B, V, C) and
normalised points (B, V, P, 2), as the eager ``pred_logits`` / ``pred_points``.

The graph checks nothing (an ONNX graph cannot raise); the eager model's input checks run in the runner.
"""

from __future__ import annotations

import torch
from torch import nn

from safemap_geo.models.bev_encoder import SparseLifter
from safemap_geo.models.gpvr import GPVR
from safemap_geo.models.maptr import MapTRLite

__all__ = [
    "INPUT_NAMES",
    "OUTPUT_NAMES",
    "DenseGPVR",
    "DenseLifter",
    "MapExportGraph",
    "available_pv",
    "csr_to_padded",
]

INPUT_NAMES = ("images", "view_mask")
OUTPUT_NAMES = ("pred_logits", "pred_points")


def csr_to_padded(matrix: torch.Tensor, width: int | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Rows of a sparse CSR matrix (R, K) as a padded (column, value) table.

    Args:
        matrix: sparse CSR (R, K).
        width: columns of the table (default: the most entries in a row).

    Returns:
        ``(index (R, width) long, weight (R, width))``: row r's entries in its first slots, padding index 0
        with weight 0, so ``(weight * x[index]).sum(-1) == matrix @ x`` for a vector x (K,).
    """
    crow, col, val = matrix.crow_indices(), matrix.col_indices(), matrix.values()
    counts = crow[1:] - crow[:-1]
    most = int(counts.max()) if counts.numel() else 0
    width = max(1, most) if width is None else int(width)
    if most > width:
        raise ValueError(f"csr_to_padded: a row has {most} entries, more than width={width}")
    rows = torch.repeat_interleave(torch.arange(counts.numel(), device=col.device), counts)
    slot = torch.arange(col.numel(), device=col.device) - crow[rows]
    index = torch.zeros(counts.numel(), width, dtype=torch.long, device=col.device)
    weight = torch.zeros(counts.numel(), width, dtype=val.dtype, device=col.device)
    index[rows, slot] = col
    weight[rows, slot] = val
    return index, weight


def available_pv(model: MapTRLite, images: torch.Tensor, view_mask: torch.Tensor) -> torch.Tensor:
    """The model's PV features with the CNN run on the available views only.

    Args:
        model: the map model (its ``extract_pv``).
        images: (B, N, 3, H, W).
        view_mask: (B, N) bool, True = available.

    Returns:
        (B, N, C, h, w): the available views' features, zeros in the missing slots (which the eager models
        never read: the lifter zeroes them, G-PVR replaces them). The K = ``view_mask.sum()`` available views
        of the batch are gathered into one CNN batch of dynamic size, so a missing camera costs no
        convolutions, and the features are put back in place by a gather from ``[zeros; features]``.
    """
    b, n = images.shape[:2]
    flat = view_mask.reshape(b * n)
    keep = torch.nonzero(flat).reshape(-1)  # (K,)
    if torch.compiler.is_exporting():  # torch.export: K >= 1 (a sample has a view), so the CNN is not empty
        torch.sym_constrain_range_for_size(keep.shape[0], min=1)
    views = images.reshape(b * n, *images.shape[2:]).index_select(0, keep)
    feats = model.extract_pv(views[None])[0]  # (K, C, h, w)
    taken = flat.long()
    source = torch.cumsum(taken, 0) * taken  # slot -> row of [zeros; feats]
    padded = torch.cat([torch.zeros_like(feats[:1]), feats])
    return padded.index_select(0, source).reshape(b, n, *feats.shape[1:])


class DenseLifter(nn.Module):
    """:class:`~safemap_geo.models.bev_encoder.SparseLifter` (modes ``sum`` and ``mean``) as one row gather.

    Args:
        lifter: the lifter to copy (its tap matrices for features of ``feature_size``).
        feature_size: ``(h, w)`` of the perspective-view features.

    The taps of every (BEV cell, height) are a padded table ``pixel`` (Hb * Wb, Z, R) of flat pixel indices
    ``n * h * w + row * w + col`` and their bilinear ``weight``, padding pixel 0 with weight 0. The features
    are laid out channels-last, one row of C values per (pixel, height), so the whole lift is one ``Gather``
    of contiguous rows (B, Hb * Wb * Z * R, C), one weighting and one sum: gathering single values along the
    last axis instead costs about ten times as much in onnxruntime.

    ``forward(features (B, N, Z, C, h, w) | (B, N, C, h, w), mask (B, N) float) -> (bev (B, C, Hb, Wb),
    coverage (B, Hb, Wb))``, equal to the sparse lifter's to float rounding.
    """

    def __init__(self, lifter: SparseLifter, feature_size: tuple[int, int]) -> None:
        super().__init__()
        if lifter.mode not in ("sum", "mean"):
            raise ValueError(f"DenseLifter: lifter mode {lifter.mode!r} is not supported (sum, mean)")
        h, w = feature_size
        ref = lifter.visible
        mats = lifter.tap_matrices(h, w, ref.device, ref.dtype)
        width = max(int((m.crow_indices()[1:] - m.crow_indices()[:-1]).max()) for m, _ in mats)
        tables = [csr_to_padded(m, width) for m, _ in mats]
        self.register_buffer("pixel", torch.stack([t[0] for t in tables], 1))  # (Hb*Wb, Z, R)
        self.register_buffer("weight", torch.stack([t[1] for t in tables], 1))
        self.register_buffer("visible", lifter.visible.clone())  # (N, Z * Hb * Wb)
        self.mode, self.shape, self.num_heights = lifter.mode, lifter.shape, lifter.num_heights

    def rows(self, per_height: bool) -> torch.Tensor:
        """(Hb * Wb * Z * R,) row of each tap in the channels-last features: ``pixel * Z + z`` for per-height
        features (rows (N, h, w, Z)), else ``pixel`` (rows (N, h, w))."""
        if not per_height:
            return self.pixel.reshape(-1)
        z = self.num_heights
        heights = torch.arange(z, device=self.pixel.device)[None, :, None]
        return (self.pixel * z + heights).reshape(-1)

    def forward(self, features: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        z, (hb, wb) = self.num_heights, self.shape
        per_height = features.ndim == 6
        b, n = features.shape[:2]
        c = features.shape[-3]
        cells, _, taps = self.pixel.shape
        features = features * mask.reshape(b, n, *([1] * (features.ndim - 2)))
        order = (0, 1, 4, 5, 2, 3) if per_height else (0, 1, 3, 4, 2)
        values = features.permute(*order).reshape(b, -1, c)  # (B, N * h * w [* Z], C)
        sampled = values.index_select(1, self.rows(per_height)).reshape(b, cells, z * taps, c)
        count = (mask @ self.visible.to(features.dtype)).reshape(b, z, cells)
        if self.mode == "sum":  # the mean over the cameras of each height, summed over the heights
            scale = 1.0 / count.clamp(min=1.0).transpose(1, 2)  # (B, Hb*Wb, Z)
        else:  # the mean over every (camera, height) sample
            scale = (1.0 / count.sum(1).clamp(min=1.0))[:, :, None].expand(b, cells, z)
        wts = (self.weight.to(features.dtype)[None] * scale[..., None]).reshape(b, cells, 1, z * taps)
        total = (wts @ sampled).reshape(b, cells, c)  # a (1, Z*R) @ (Z*R, C) product per cell
        return total.transpose(1, 2).reshape(b, c, hb, wb), count.sum(1).reshape(b, hb, wb)


class DenseGPVR(nn.Module):
    """G-PVR inference with the view mask as a tensor input: a bank of every layout's plan (module docstring).

    Args:
        gpvr: the trained :class:`~safemap_geo.models.gpvr.GPVR` (its learnt modules are shared, not copied).
        max_missing: reconstructions per sample (1 .. N - 1); masks with more missing views are not served.

    ``forward(pv (B, N, C, h, w), mask (B, N) bool) -> (B, N, C, h, w)``: ``pv`` with its missing slots
    replaced by their reconstructions (the eager ``Reconstruction.pv`` to float rounding).
    """

    def __init__(self, gpvr: GPVR, max_missing: int) -> None:
        super().__init__()
        n = len(gpvr.rig)
        if not 1 <= int(max_missing) <= n - 1:
            raise ValueError(
                f"max_missing must be in [1, {n - 1}] for a rig of {n} cameras, got {max_missing}"
            )
        self.gpvr, self.num_cameras, self.max_missing = gpvr, n, int(max_missing)
        self.register_buffer("bits", 2 ** torch.arange(n), persistent=False)
        if gpvr.sampler is None:  # mean: no plan
            return
        like = gpvr.query
        h, w = gpvr.feature_size
        m = gpvr.attention.num_heads
        # (missing camera, available set) layouts with 1 .. max_missing views missing, grouped by panorama
        # width
        groups: dict[int, list[tuple[int, list[int], int]]] = {}
        for code in range(1, 2**n - 1):
            available = [i for i in range(n) if code >> i & 1]
            if n - len(available) <= self.max_missing:
                for cam in (i for i in range(n) if not code >> i & 1):
                    groups.setdefault(len(available), []).append((cam, available, code))
        table = torch.zeros(n, 2**n, dtype=torch.long)  # row 0 of the bank: no taps (the unused job slots)
        rows: list[tuple[torch.Tensor, torch.Tensor]] = []
        for jobs in groups.values():
            _, job, camera, pixel, operator = gpvr.layout_plans(
                [j[0] for j in jobs], [j[1] for j in jobs], like
            )
            p = camera.numel()
            index, weight = csr_to_padded(operator.cpu())  # rows (job, q, m), columns m * P + p
            head, col = index // p, index % p
            flat = head * (n * h * w) + camera.cpu()[col] * (h * w) + pixel.cpu()[col]  # per-head value table
            flat, weight = (
                flat.reshape(len(jobs), -1, flat.shape[-1]),
                weight.reshape(len(jobs), -1, weight.shape[-1]),
            )
            for k, (cam, _, code) in enumerate(jobs):
                table[cam, code] = len(rows) + 1
                rows.append((flat[k], weight[k]))
        everyone = [[i for i in range(n) if i != cam] for cam in range(n)]
        queries = gpvr.layout_plans(list(range(n)), everyone, like)[
            0
        ]  # (N, Q, C): depends on the camera only
        width = max(r[0].shape[1] for r in rows)
        q = h * w
        index = torch.zeros(len(rows) + 1, q * m, width, dtype=torch.long)
        weight = torch.zeros(len(rows) + 1, q * m, width, dtype=like.dtype)
        for i, (flat, wts) in enumerate(rows, start=1):
            index[i, :, : flat.shape[1]] = flat
            weight[i, :, : wts.shape[1]] = wts
        self.register_buffer("table", table.reshape(-1))  # (N * 2^N,) bank row of (missing camera, mask code)
        self.register_buffer("index", index.reshape(len(rows) + 1, q, m, width))
        self.register_buffer("weight", weight.reshape(len(rows) + 1, q, m, width))
        self.register_buffer("queries", queries.detach().clone())  # (N, Q, C)

    def _chosen(self, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(cameras (B, J), missing (B, J) bool): the J = max_missing lowest-index missing cameras per
        sample."""
        n = self.num_cameras
        rank = torch.arange(n, 0, -1, device=mask.device, dtype=torch.float32)
        score = (~mask).to(
            torch.float32
        ) * rank  # missing cameras by ascending index, then the available ones
        cams = torch.topk(score, self.max_missing, dim=1).indices
        return cams, torch.gather(~mask, 1, cams)

    def forward(self, pv: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        b, n, c, h, w = pv.shape
        keep = mask[:, :, None, None, None]
        if self.gpvr.sampler is None:
            m = mask.to(pv.dtype)[:, :, None, None, None]
            mean = (pv * m).sum(1, keepdim=True) / m.sum(1, keepdim=True).clamp(min=1.0)
            return torch.where(keep, pv, mean.expand_as(pv))
        g = self.gpvr
        heads = g.attention.num_heads
        d = c // heads
        cams, missing = self._chosen(mask)  # (B, J)
        j = cams.shape[1]
        code = (mask.long() * self.bits).sum(1)  # (B,)
        rows = self.table[cams * (2**n) + code[:, None]]  # (B, J) bank rows
        idx, wts = self.index[rows], self.weight[rows].to(pv.dtype)  # (B, J, Q, M, R)
        values = pv.permute(0, 1, 3, 4, 2).reshape(b, n * h * w, c)
        if g.attention.value_proj is not None:
            values = g.attention.value_proj(values)
        per_sample = heads * n * h * w  # rows (head, camera, pixel) of d values, sample after sample
        values = values.reshape(b, n * h * w, heads, d).permute(0, 2, 1, 3).reshape(b * per_sample, d)
        q, r = idx.shape[2], idx.shape[4]
        start = torch.arange(b, device=pv.device)[:, None] * per_sample
        flat = (idx.reshape(b, -1) + start).reshape(-1)  # one gather of contiguous d-rows for the batch
        sampled = values.index_select(0, flat).reshape(b, j, q, heads, r, d)
        attended = (wts[..., None, :] @ sampled).reshape(b, j, q, c)  # (1, R) @ (R, d) per (query, head)
        x = self.queries.to(pv.dtype)[cams] + g.attention.output_proj(attended)  # (B, J, Q, C)
        x = x.reshape(b * j, q, c)
        for block in g.blocks:
            x = block(x)
        x = g.proj_out(g.norm_out(x)).transpose(1, 2).reshape(b, j, c, h, w)
        onehot = (cams[..., None] == torch.arange(n, device=pv.device)) & missing[..., None]  # (B, J, N)
        rec = torch.einsum("bjn,bjchw->bnchw", onehot.to(pv.dtype), x)
        return torch.where(keep, pv, rec)


class MapExportGraph(nn.Module):
    """The inference function of a MapTRLite or SafeMap model with static shapes (module docstring).

    Args:
        model: a :class:`~safemap_geo.models.maptr.MapTRLite` or SafeMap (put in eval mode; BatchNorm uses
            its running statistics).
        max_missing: SafeMap with G-PVR only: reconstructions per sample (default N - 1: every mask).

    ``forward(images (B, N, 3, H, W), view_mask (B, N) bool) -> (pred_logits (B, V, C), pred_points
    (B, V, P, 2))``.
    """

    def __init__(self, model: MapTRLite, max_missing: int | None = None) -> None:
        super().__init__()
        if not isinstance(model, MapTRLite):
            raise ValueError(
                f"MapExportGraph: model must be a MapTRLite or SafeMap, got {type(model).__name__}"
            )
        if model.depth_lifter is not None:
            raise ValueError(
                "MapExportGraph: the depth-weighted lift (model.depth_lift) has no export graph; export a "
                "model with the masked-mean lift"
            )
        model.eval()
        self.model = model
        n = len(model.rig)
        h, w = model.rig.image_size
        size = model.extract_pv(torch.zeros(1, n, 3, h, w, device=model.bev_encoder.coords.device)).shape[-2:]
        self.lifter = DenseLifter(model.bev_encoder.lifter, tuple(size))
        gpvr = getattr(model, "gpvr", None)
        self.max_missing = None if gpvr is None else (n - 1 if max_missing is None else int(max_missing))
        self.gpvr = None if gpvr is None else DenseGPVR(gpvr, self.max_missing)

    @property
    def kind(self) -> str:
        """``"safemap"`` (G-PVR in the graph) or ``"baseline"`` (masked lifting of the available views)."""
        return "baseline" if self.gpvr is None else "safemap"

    def example_inputs(self, batch: int = 1) -> tuple[torch.Tensor, ...]:
        """Inputs in :data:`INPUT_NAMES` order for tracing: zero images and an all-True mask."""
        n = len(self.model.rig)
        h, w = self.model.rig.image_size
        device = self.model.bev_encoder.coords.device
        return (
            torch.zeros(batch, n, 3, h, w, device=device),
            torch.ones(batch, n, dtype=torch.bool, device=device),
        )

    def lift_reconstruction(self, pv: torch.Tensor, view_mask: torch.Tensor) -> torch.Tensor:
        """The BEV of SafeMap's ``lift_reconstruction`` with the dense lifter: ``gpvr.lift=mean`` lifts every
        view as if observed; ``observed`` / ``gate`` lift the observed and the reconstructed slots apart and
        combine them (:mod:`~safemap_geo.models.evidence`)."""
        model, enc = self.model, self.model.bev_encoder
        projected = enc.project_pv(pv)
        mask = view_mask.to(pv.dtype)
        if model.evidence is None:
            return enc.encode(*self.lifter(projected, torch.ones_like(mask)))
        observed, observed_count = self.lifter(projected, mask)
        rebuilt, rebuilt_count = self.lifter(projected, 1.0 - mask)
        raster = model.evidence(observed, observed_count, rebuilt, rebuilt_count, enc.inv_heights)
        return enc.encode(raster, observed_count)

    def forward(self, images: torch.Tensor, view_mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        model = self.model
        if self.gpvr is None and model.masking_style == "naive":  # black images lifted like real views
            pv = model.extract_pv(images, view_mask)
            lift_mask = torch.ones_like(view_mask)
        else:
            pv = available_pv(model, images, view_mask)
            lift_mask = view_mask
        enc = model.bev_encoder
        if self.gpvr is None:
            bev = enc.encode(*self.lifter(enc.project_pv(pv), lift_mask.to(pv.dtype)))
        else:
            bev = self.lift_reconstruction(self.gpvr(pv, view_mask), view_mask)
        out = model.decode(bev)
        return out["pred_logits"], out["pred_points"]
