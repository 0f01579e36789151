"""G-PVR's sampling plans, as pure functions: the batches of reconstruction jobs, the reference points of
their panorama layouts and the query-only plan of the deformable attention.

A job is one missing (sample, camera) pair. The J jobs whose panoramas have one width T are reconstructed as
one batch (:func:`width_groups`, :func:`in_job_order`); each job's Q = h * w queries attend around K
reference points in its panorama (:func:`layout_inputs`). Where the queries do not depend on the input (no
autograd), the attention's sampling locations and weights are constants, so they reduce to the P
perspective-view pixels they read and a sparse operator over them (:func:`read_plan`): a reconstruction then
gathers those pixels (:func:`read_pixels`) and builds no panorama. :class:`~safemap_geo.models.gpvr.GPVR`
caches both (:class:`PlanCacheMixin`).

Caches and when they are dropped (explicitly; nothing is inferred from tensor internals):

- the panorama index and reference points of each layout combination depend on the sampler's draws only:
  they follow the sampler's :attr:`~safemap_geo.models.samplers.ReferenceSampler.generation`, which every
  redraw and every checkpoint load advances;
- the inference plans depend on the parameters: they are made and kept only in eval mode without autograd,
  and dropped by :meth:`~PlanCacheMixin.train` / ``eval()`` (any mode switch), by ``load_state_dict`` (of
  the module or of any model holding it), by every forward with autograd (an optimiser step may follow it)
  and by :meth:`~PlanCacheMixin.clear_cache`. Plans are keyed by the device and dtype of the inputs and of
  the parameters, so ``to()`` / ``half()`` never serve a plan of another placement. In training mode the plan
  is recomputed at every call. Editing parameters or draws in place by hand in eval mode (outside
  ``load_state_dict`` and outside an autograd step) needs a :meth:`~PlanCacheMixin.clear_cache` before the
  next inference.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Self

import torch

from safemap_geo.geometry.rig import CameraRig
from safemap_geo.models.attention import DeformableAttention, sampling_operator
from safemap_geo.models.panorama import PanoramaLayout, panorama_index
from safemap_geo.models.samplers import ReferenceSampler

__all__ = [
    "PlanCacheMixin",
    "in_job_order",
    "layout_inputs",
    "mean_of_views",
    "plan_dtype",
    "read_pixels",
    "read_plan",
    "width_groups",
]


def mean_of_views(pv: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean (B, C, h, w) of the available views of pv (B, N, C, h, w), mask (B, N) bool True = available
    (missing slots masked out, never read)."""
    m = mask.to(pv.dtype)[:, :, None, None, None]
    total = torch.where(m > 0, pv, torch.zeros_like(pv)).sum(1)
    return total / m.sum(1).clamp(min=1.0)


def width_groups(widths: Sequence[int]) -> list[list[int]]:
    """The jobs, given the (J,) panorama width of each, grouped by width: groups in order of first
    appearance, jobs in input order within a group."""
    groups: dict[int, list[int]] = {}
    for j, width in enumerate(widths):
        groups.setdefault(width, []).append(j)
    return list(groups.values())


def in_job_order(parts: Sequence[torch.Tensor], groups: Sequence[Sequence[int]]) -> torch.Tensor:
    """The results (J_g, ...) of the groups of :func:`width_groups`, put back in job order: (J, ...)."""
    order = [j for js in groups for j in js]
    inverse = torch.argsort(torch.tensor(order, device=parts[0].device))
    return torch.cat(parts)[inverse]


def plan_dtype(dtype: torch.dtype) -> torch.dtype:
    """The dtype a plan is built in: float32 for reduced precision (bf16-mixed autocast; CPU has no
    bfloat16 sparse kernel), else ``dtype``."""
    return torch.float32 if dtype in (torch.bfloat16, torch.float16) else dtype


def layout_inputs(
    sampler: ReferenceSampler,
    layouts: Sequence[PanoramaLayout],
    rigs: Sequence[tuple[str | None, CameraRig | None]],
    height: int,
    like: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Panorama index and reference points of J layouts of one panorama width.

    Args:
        sampler: the reference-point sampler (its stored draws; nothing is drawn).
        layouts: J panorama layouts.
        rigs: J ``(fingerprint, rig)``, the calibration of each job (``(None, None)``: the sampler's rig).
        height: h, rows of the PV feature maps.
        like: a tensor of the device and dtype of the PV features.

    Returns:
        ``(index (J, T), reference (J, Q, K, 2))``: the panorama index (:func:`panorama_index`) and the
        reference points in ``[-1, 1]``, in :func:`plan_dtype` of ``like``; on ``like``'s device.
    """
    index = panorama_index(layouts).to(like.device)
    ref = torch.stack([sampler(lay, height, rig=rig) for lay, (_, rig) in zip(layouts, rigs)])
    ref = ref.to(device=like.device, dtype=plan_dtype(like.dtype))
    return index, ref * 2.0 - 1.0


def read_plan(
    attention: DeformableAttention,
    query: torch.Tensor,
    ref: torch.Tensor,
    index: torch.Tensor,
    feature_size: tuple[int, int],
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """The PV pixels the deformable attention of J jobs reads from their panoramas, and its operator.

    Args:
        attention: the deformable attention.
        query: (J, Q, C) the normalised queries.
        ref: (J, Q, K, 2) reference points in ``[-1, 1]``; the plan is built in their dtype.
        index: (J, T) panorama index (``camera * w + column`` of each panorama column).
        feature_size: ``(h, w)`` of the PV feature maps.

    Returns:
        ``(job (P,), camera (P,), pixel (P,), operator)``: job ``job[p]`` reads camera ``camera[p]`` at flat
        pixel ``pixel[p]`` = ``y * w + x``, and the sparse sampling operator over those P pixels
        (:func:`~safemap_geo.models.attention.sampling_operator`).
    """
    h, w = feature_size
    width = index.shape[1]
    locations, weights = attention.sampling_plan(query, ref, (h, width))
    pixels, operator = sampling_operator(
        locations.to(ref.dtype), weights.to(ref.dtype), (h, width)
    )  # (J, h, T) pixels
    job, rest = pixels // (h * width), pixels % (h * width)
    source = index[job, rest % width]  # camera * w + column of each panorama pixel
    return job, source // w, (rest // width) * w + source % w, operator


def read_pixels(
    pv: torch.Tensor, bi: torch.Tensor, job: torch.Tensor, camera: torch.Tensor, pixel: torch.Tensor
) -> torch.Tensor:
    """(P, C) the values of pv (B, N, C, h, w) at the P pixels of a :func:`read_plan`, job j from sample
    ``bi[j]``."""
    _, n, c, h, w = pv.shape
    return pv.reshape(-1, c, h * w)[bi[job] * n + camera, :, pixel]


def _clear_cache_after_load(module: PlanCacheMixin, incompatible_keys) -> None:
    """``load_state_dict`` post hook: new parameters and draws, so no cached plan or reference point holds."""
    module.clear_cache()


class PlanCacheMixin:
    """The cached panorama inputs and inference plans of :class:`~safemap_geo.models.gpvr.GPVR`, when they
    are dropped (module docstring), and the inference-time plans they serve (:meth:`layout_plans`).

    A mixin before ``nn.Module``: the module calls :meth:`_init_plan_caches` in its ``__init__`` and has
    ``sampler`` (None: nothing to plan), ``feature_size``, the query map ``query`` with ``rays`` and
    ``_queries``, ``norm_query``, ``attention`` and the panorama layouts ``layout_key`` / ``layout``.
    """

    def _init_plan_caches(self) -> None:
        # per panorama-layout combination: (panorama index, reference points) of the sampler's draws of
        # generation _static_generation (see _static_inputs)
        self._static: dict[tuple, tuple[torch.Tensor, torch.Tensor]] = {}
        self._static_generation: int | None = None
        # eval mode without autograd: per layout combination, the query-only part (queries, the pixels read
        # and the sampling operator), see _inference_plan; dropped on parameter changes (module docstring)
        self._plans: dict[tuple, tuple[torch.Tensor, ...]] = {}
        self.register_load_state_dict_post_hook(_clear_cache_after_load)

    def clear_cache(self) -> None:
        """Forget everything cached from the parameters and the sampler's draws (inference plans, reference
        points); the next forward recomputes it. Called on mode switches and checkpoint loads; call it after
        editing parameters or draws in place by hand."""
        self._static.clear()
        self._static_generation = None
        self._plans.clear()
        if self.sampler is not None:
            self.sampler.draws_changed()

    def __getstate__(self) -> dict:
        state = dict(super().__getstate__())
        state["_static"], state["_plans"] = {}, {}  # rebuilt on demand (sparse operators do not deep-copy)
        state["_static_generation"] = None
        return state

    def train(self, mode: bool = True) -> Self:
        """Set training mode (``eval()`` = ``train(False)``) and drop the cached inference plans: training,
        where the parameters move, begins or ends here."""
        out = super().train(mode)
        self._plans.clear()
        return out

    def _static_inputs(
        self,
        keys: Sequence[tuple],
        layouts: Sequence[PanoramaLayout],
        like: torch.Tensor,
        rigs: Sequence[tuple[str | None, CameraRig | None]] | None = None,
    ):
        """(cache key, panorama index (J, T), reference points (J, Q, K, 2) in [-1, 1]) of J layouts, cached.

        Both depend only on the layouts and the sampler's stored draws (no gradient), so they are computed
        once per layout combination and kept while the sampler's draws stay the same (its ``generation``: a
        redraw or a checkpoint load advances it and empties this cache, and with it the plans made from these
        points).
        """
        rigs = [(None, None)] * len(layouts) if rigs is None else rigs
        if self._static_generation != self.sampler.generation:
            self._static.clear()
            self._plans.clear()
            self._static_generation = self.sampler.generation
        key = (tuple(keys), like.device, like.dtype, torch.is_inference_mode_enabled())
        hit = self._static.get(key)
        if hit is None:
            if len(self._static) > 256:  # bounded: many random combinations at evaluation
                self._static.clear()
            hit = self._static[key] = layout_inputs(self.sampler, layouts, rigs, self.feature_size[0], like)
        return (key, *hit)

    def _inference_plan(
        self,
        static_key: tuple,
        cameras: torch.Tensor,
        ref: torch.Tensor,
        index: torch.Tensor,
        rays: torch.Tensor,
    ):
        """Without autograd: the query-only part of J reconstructions from panoramas of index (J, T), cached.

        Returns ``(queries (J, Q, C), job (P,), camera (P,), pixel (P,), operator)``: the query maps and the
        :func:`read_plan` of the deformable attention.

        None of it depends on the input features: it is a function of the learnt query map, the cameras' rays
        and the reference points only, so in eval mode it is cached per ``static_key`` (layout combination,
        input device and dtype, :meth:`_static_inputs`) and the parameters' device and dtype, until the
        parameters may change (module docstring); in training mode it is recomputed at every call. A
        reconstruction then gathers and projects only the pixels some sampling point reads (no panorama is
        built) and applies the operator: the same result as the autograd path (to float rounding) at a
        fraction of the cost.
        """
        key = (static_key, self.query.device, self.query.dtype)
        hit = None if self.training else self._plans.get(key)
        if hit is not None:
            return hit
        with torch.autocast(
            ref.device.type, enabled=False
        ):  # a constant: built in the reference points' dtype
            query = self._queries(cameras, ref.dtype, rays)
            plan = (query, *read_plan(self.attention, self.norm_query(query), ref, index, self.feature_size))
        if self.training:  # the parameters move between calls
            return plan
        if (
            len(self._plans) > 32
        ):  # bounded (an entry of J reconstructions holds ~0.3 MB x J): random masks rarely repeat
            self._plans.clear()
        self._plans[key] = plan
        return plan

    @torch.no_grad()
    def layout_plans(self, missing: Sequence[int], available: Sequence[Sequence[int]], like: torch.Tensor):
        """The inference-time plans of J reconstructions (what :meth:`~safemap_geo.models.gpvr.GPVR.forward`
        uses without autograd).

        Args:
            missing: J rig indices of the cameras to reconstruct.
            available: J lists of the rig indices of the available cameras, all of one length (one panorama
                width).
            like: a tensor of the device and dtype of the PV features.

        Returns:
            ``(query (J, Q, C), job (P,), camera (P,), pixel (P,), operator)``: the query maps before the
            attention, the P perspective-view pixels the deformable attention reads (job, rig camera, flat
            pixel ``y * w + x``) and its sparse sampling operator (J * Q * M, M * P)
            (:func:`~safemap_geo.models.attention.sampling_operator`).
        """
        if self.sampler is None:
            raise ValueError("GPVR.layout_plans: the mean variant has no attention plan")
        if len(missing) != len(available) or not missing or len({len(a) for a in available}) != 1:
            raise ValueError(
                "GPVR.layout_plans: need J >= 1 missing cameras and J available lists of one length"
            )
        keys = [self.layout_key(m, a) for m, a in zip(missing, available)]
        static_key, index, ref = self._static_inputs(keys, [self.layout(*k) for k in keys], like)
        cameras = torch.tensor([k[0] for k in keys], dtype=torch.long, device=like.device)
        return self._inference_plan(static_key, cameras, ref, index, self.rays[cameras])
