"""Run a model over a data loader under several evaluation conditions and score each with Chamfer AP.

A pure function of the model, the loader and the conditions: every batch is loaded once and fed to the
model under each condition (:func:`safemap_geo.lit.conditions.condition_inputs`), so all conditions see the
same samples; ``random:`` combinations and corruptions are seeded by the sample index, so two models (a
baseline and SafeMap) are benchmarked on identical inputs. The conditions that only drop views (full,
missing, persistent, random) share one per-view feature extraction per batch when the model offers
``extract_pv`` and ``forward_pv`` (MapTRLite, SafeMap), and run stacked: several conditions in one forward.
On sequences, a model that reads the previous key frame (``previous_frame``) also extracts that frame's
features once per batch; every condition, corruptions included (they act on the current frame only), reads
them with its own views of that frame dropped.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import torch
from torch import nn

from safemap_geo.geometry.bev_grid import BevGrid
from safemap_geo.lit import metrics
from safemap_geo.lit.conditions import Condition, condition_inputs
from safemap_geo.lit.view_masking import ablate_previous, previous_inputs
from safemap_geo.models.maptr import PreviousFrame
from safemap_geo.models.temporal import TemporalInputs
from safemap_geo.utils.logging import get_logger
from safemap_geo.utils.memory import release_free_memory

__all__ = ["BenchmarkResult", "masked_features", "run_benchmark", "shares_features"]

log = get_logger(__name__)


@dataclass
class BenchmarkResult:
    """Scores and the raw material for pictures.

    Attributes:
        rows: one dict per condition: ``condition`` (str), ``mAP`` (float), ``AP`` ({class: float}),
            ``num_samples`` (int).
        predictions: condition -> per-sample decoded predictions (``metrics.decode_outputs`` dicts).
        ground_truths: per-sample GT dicts (``metrics.ground_truth``).
        keys: per-sample indices.
        matches: condition -> its match record (``keep_matches=True``; ``eval.bootstrap``), else empty.
        scenes: per-sample scene (``meta["scene"]`` of real data, whose key frames share one; else the index).
        prev_T_ego: per-sample (4, 4) current ego -> the previous key frame the model reads (its
            ``temporal_frame``, else t-1; sequences; empty for single frames).
    """

    rows: list[dict[str, Any]] = field(default_factory=list)
    predictions: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    ground_truths: list[dict[str, Any]] = field(default_factory=list)
    keys: list[int] = field(default_factory=list)
    scenes: list[str] = field(default_factory=list)
    matches: dict[str, dict[str, Any]] = field(default_factory=dict)
    prev_T_ego: list[Any] = field(default_factory=list)


_EMPTY = {"pts": [], "labels": [], "scores": []}


def _predict(
    model: nn.Module,
    images: torch.Tensor | None,
    mask: torch.Tensor,
    grid: BevGrid,
    top_k: int,
    batch: Mapping[str, Any] | None = None,
    prev: TemporalInputs | None = None,
    pv: torch.Tensor | None = None,
    previous: PreviousFrame | None = None,
) -> list[dict[str, Any]]:
    """Decoded predictions of a batch; a sample with no available view predicts nothing (all its GT missed).

    ``batch`` gives the per-sample calibration and ``prev`` the previous frames. With ``pv`` (S, N, C, h, w),
    the features of the masked images (:func:`masked_features`) of S = k x B stacked samples (sample ``j``
    is the batch's sample ``j % B``), the model runs from them (``model.forward_pv``) instead of from
    ``images``, with ``previous`` (S samples) as its previous frame.
    """
    seen = mask.any(dim=1)
    out: list[dict[str, Any]] = [dict(_EMPTY) for _ in range(mask.shape[0])]
    idx = seen.nonzero().flatten().tolist()
    if idx:
        if pv is None:
            calibration = metrics.calibration_inputs(batch, images.device, idx) if batch is not None else {}
            kwargs = {} if prev is None else {"prev": TemporalInputs(*(t[idx] for t in prev))}
            outputs = model(images[idx], view_mask=mask[idx], **calibration, **kwargs)
        else:
            rows = [i % len(batch["images"]) for i in idx] if batch is not None else idx
            given = metrics.calibration_inputs(batch, pv.device, rows) if batch is not None else {}
            calibration = model.calibration(given.get("intrinsics"), given.get("ego_T_cam"), len(rows))
            before = None if previous is None else PreviousFrame(*(t[idx] for t in previous))
            outputs = model.forward_pv(pv[idx], mask[idx], calibration, before)
        for i, pred in zip(idx, metrics.decode_outputs(outputs, grid, top_k)):
            out[i] = pred
    return out


# conditions that only drop views: their inputs are the complete images with some views zeroed
_VIEW_KINDS = ("full", "missing", "persistent", "random", "persistent-random")

# a view-dropping condition to run from shared features: (name, view mask (B, N), mask of the previous
# frame the model reads (B, N), or None on single frames)
_Pending = tuple[str, torch.Tensor, torch.Tensor | None]


def _stacked(
    items: Sequence[_Pending],
    max_samples: int,
    features: tuple[torch.Tensor, torch.Tensor],
    before: PreviousFrame | None = None,
) -> Iterable[tuple[list[str], torch.Tensor, torch.Tensor, PreviousFrame | None]]:
    """Conditions' inputs stacked into batches of at most ``max_samples`` samples, those with every view
    available apart from those with views missing (SafeMap takes another path for them): ``(names, pv, mask,
    previous frame)``. The features come from ``features`` (complete, blank) and ``before`` (the complete
    previous frame), one stack at a time."""
    for complete in (True, False):
        group = [it for it in items if bool(it[1].all()) == complete]
        per = max(1, max_samples // max(1, group[0][1].shape[0])) if group else 1
        for start in range(0, len(group), per):
            part = group[start : start + per]
            mask = torch.cat([it[1] for it in part])
            previous = None
            if part[0][2] is not None:
                previous = _masked_previous(before, features[1], torch.cat([it[2] for it in part]))
            yield [it[0] for it in part], masked_features(*features, mask), mask, previous


def shares_features(model: nn.Module) -> bool:
    """Whether the model can run from per-view features (``extract_pv`` + ``forward_pv``), so that the
    conditions that only drop views share one feature extraction per batch."""
    return callable(getattr(model, "extract_pv", None)) and callable(getattr(model, "forward_pv", None))


def masked_features(complete: torch.Tensor, blank: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Per-view features of the images with the views marked False zeroed, under one or several masks.

    Args:
        complete: (B, N, C, h, w) features of the complete images.
        blank: (1, 1, C, h, w) features of a zero image.
        mask: (k x B, N) bool, True = the view is available; row ``j`` masks ``complete``'s sample ``j % B``
            (k conditions of the batch, stacked).

    Returns:
        (k x B, N, C, h, w): ``complete`` where ``mask``, else ``blank`` (what extracting the masked images
        gives, the backbone being per image in evaluation mode).
    """
    b, n = complete.shape[:2] if complete.ndim == 5 else (0, 0)
    if mask.ndim != 2 or mask.dtype != torch.bool or b == 0 or mask.shape[1] != n or mask.shape[0] % b:
        raise ValueError(
            f"masked_features: need complete (B, N, C, h, w) and a (k x B, N) bool mask, got "
            f"{tuple(complete.shape)} and {tuple(mask.shape)} {mask.dtype}"
        )
    k = mask.shape[0] // b
    out = torch.where(mask.reshape(k, b, n)[..., None, None, None], complete[None], blank.to(complete.dtype))
    return out.reshape(k * b, *complete.shape[1:])


def _masked_previous(before: PreviousFrame, blank: torch.Tensor, seen: torch.Tensor) -> PreviousFrame:
    """The previous frame of k stacked conditions from the complete one (B samples): its views marked False
    in ``seen`` (k x B, N) get the blank view (:func:`masked_features`), its pose is repeated k times."""
    k = seen.shape[0] // before.pv.shape[0]
    return PreviousFrame(masked_features(before.pv, blank, seen), seen, before.prev_T_ego.repeat(k, 1, 1))


def _reads_previous(model: nn.Module) -> bool:
    """Whether the model reads the previous key frame and can take its features apart from its images."""
    return bool(getattr(model, "uses_previous", False)) and callable(
        getattr(model, "previous_view_mask", None)
    )


@torch.no_grad()
def run_benchmark(
    model: nn.Module,
    dataloader: Iterable[Mapping[str, Any]],
    conditions: Sequence[Condition],
    camera_names: Sequence[str],
    grid: BevGrid,
    *,
    seed: int = 0,
    split: str = "val",
    top_k: int = 50,
    class_names: Sequence[str] = metrics.CLASS_NAMES,
    max_batches: int | None = None,
    device: torch.device | str | None = None,
    corruption: Mapping[str, Any] | None = None,
    condition_batch: int = 32,
    keep_matches: bool = False,
    previous_frame: str = "keep",
) -> BenchmarkResult:
    """Score ``model`` on every condition.

    Args:
        model: ``forward(images (B,N,3,H,W), view_mask (B,N) bool) -> dict`` with ``pred_logits`` (B,Q,C) and
            ``pred_points`` (B,Q,P,2) normalised; put in eval mode here.
        dataloader: collated batches (``images`` (B,N,3,H,W), ``gt_pts``, ``gt_labels``, ``meta``), not
            shuffled.
        conditions: parsed conditions (:func:`expand_conditions`).
        camera_names: the N camera names, in the images' view order.
        grid: the map window (normalised -> metres).
        seed: base seed of random view combinations and corruptions.
        split: data split name (for the corruptions).
        top_k: predictions per sample.
        class_names: class names in label order.
        max_batches: stop after this many batches (None: the whole loader).
        device: where the model runs (default: the model's parameters' device).
        corruption: options of the corruptions (protocol, native_size, resolution), see ``condition_inputs``.
        condition_batch: samples per forward when the view-dropping conditions of a batch run stacked (from
            shared features): up to ``condition_batch // B`` conditions at once.
        keep_matches: also keep every condition's match record from its scoring (``result.matches``).
        previous_frame: what sequence batches give as previous frames: ``keep``, ``blank`` or ``shuffle``
            (:func:`~safemap_geo.lit.view_masking.ablate_previous`).
    """
    if not conditions:
        raise ValueError("run_benchmark: no conditions")
    if max_batches is not None and max_batches < 1:
        raise ValueError(f"eval.max_batches must be >= 1 or null, got {max_batches}")
    if int(condition_batch) < 1:
        raise ValueError(f"run_benchmark: condition_batch must be >= 1, got {condition_batch}")
    model.eval()
    if device is None:
        p = next(model.parameters(), None)
        device = p.device if p is not None else torch.device("cpu")
    result = BenchmarkResult(predictions={str(c): [] for c in conditions})
    share = shares_features(model) and callable(getattr(model, "validate", None))
    position = 0
    for bi, batch in enumerate(dataloader):
        if max_batches is not None and bi >= max_batches:
            break
        batch = ablate_previous(batch, previous_frame)
        images = batch["images"].to(device)
        base_mask = batch.get("view_mask")
        if base_mask is not None:
            base_mask = torch.as_tensor(base_mask, dtype=torch.bool, device=device)
        b = images.shape[0]
        raw_keys = metrics.sample_keys(batch)
        keys = [k if isinstance(k, int) else position + i for i, k in enumerate(raw_keys)]
        position += b
        result.keys.extend(keys)
        result.scenes.extend(metrics.sample_scenes(batch, keys))
        if "prev_T_ego" in batch:
            poses = torch.as_tensor(batch["prev_T_ego"])
            read = min(int(getattr(model, "temporal_frame", 1)), poses.shape[1]) - 1
            result.prev_T_ego.extend(poses[:, read].double().cpu().numpy())
        result.ground_truths.extend(metrics.ground_truth(batch))
        features = None  # (complete, blank): one feature extraction for every view-dropping condition
        before = None  # the previous frame of the complete previous images, extracted once (sequences)
        pending: list[_Pending] = []
        for cond in conditions:
            imgs, mask = condition_inputs(
                cond, images, camera_names, keys, seed=seed, split=split, corruption=corruption
            )
            if base_mask is not None:
                mask = mask & base_mask
                imgs = imgs * base_mask[:, :, None, None, None].to(imgs.dtype)
            prev = previous_inputs(batch, mask, persistent=cond.persistent)
            if share and prev is not None and not _reads_previous(model):
                prev = None  # a single-frame model on sequence data
            if not share or (prev is None and cond.kind not in _VIEW_KINDS):
                result.predictions[str(cond)].extend(_predict(model, imgs, mask, grid, top_k, batch, prev))
                continue
            if features is None:
                full = (
                    images
                    if base_mask is None
                    else images * base_mask[:, :, None, None, None].to(images.dtype)
                )
                model.validate(full)  # shapes, NaN / inf (masks are checked per condition)
                features = (model.extract_pv(full), model.extract_pv(torch.zeros_like(full[:1, :1])))
            seen = None  # the views of the previous frame this condition keeps
            if prev is not None:
                if before is None:
                    everything = torch.ones(b, len(camera_names), dtype=torch.bool, device=images.device)
                    before = model.previous_frame(
                        previous_inputs(batch, everything, persistent=False), images
                    )
                seen = model.previous_view_mask(prev.view_mask)
            if cond.kind in _VIEW_KINDS:
                pending.append((str(cond), mask, seen))
            else:  # a corruption of the current frame: its own features, the shared previous frame
                model.validate(imgs)
                previous = _masked_previous(before, features[1], seen)
                preds = _predict(
                    model, None, mask, grid, top_k, batch, pv=model.extract_pv(imgs), previous=previous
                )
                result.predictions[str(cond)].extend(preds)
        for names, pv, mask, previous in _stacked(pending, max(condition_batch, b), features, before):
            preds = _predict(model, None, mask, grid, top_k, batch, pv=pv, previous=previous)
            for j, name in enumerate(names):
                result.predictions[name].extend(preds[j * b : (j + 1) * b])
        release_free_memory()  # or heap fragmentation grows the process by ~0.7 MB per sample x corruption
        if (bi + 1) % 10 == 0:
            log.info("benchmark: %d samples x %d conditions", position, len(conditions))
    if not result.ground_truths:
        raise ValueError("run_benchmark: the data loader gave no samples")
    for cond in conditions:
        name = str(cond)
        scores = metrics.score(result.predictions[name], result.ground_truths, class_names, keep_matches)
        if keep_matches:
            result.matches[name] = scores["matches"]
        result.rows.append(
            {
                "condition": name,
                "mAP": scores["mAP"],
                "AP": scores["AP"],
                "num_samples": len(result.ground_truths),
            }
        )
        log.info("%-32s mAP %.4f", name, scores["mAP"])
    return result
