"""Run a model over a data loader under several evaluation conditions and score each with Chamfer AP.

A pure function of the model, the loader and the conditions: every batch is loaded once and fed to the
model under each condition (:func:`safemap_geo.lit.conditions.condition_inputs`), so all conditions see the
same samples; ``random:`` combinations and corruptions are seeded by the sample index, so two models (a
baseline and SafeMap) are benchmarked on identical inputs. The conditions that only drop views (full,
missing, persistent, random) share one per-view feature extraction per batch when the model declares
shared features (:class:`~safemap_geo.models.abilities.Abilities`: MapTRLite, SafeMap), and run stacked:
several conditions in one forward.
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
from safemap_geo.lit.scoring import Scoring, range_label, score_rows
from safemap_geo.lit.sequence_metrics import check_cmap, cmap_of, previous_predictions, records_of
from safemap_geo.lit.view_masking import ablate_previous, previous_inputs
from safemap_geo.models.abilities import Abilities, abilities_of
from safemap_geo.models.maptr import PreviousFrame
from safemap_geo.models.temporal import TemporalInputs
from safemap_geo.utils.logging import get_logger
from safemap_geo.utils.memory import release_free_memory

__all__ = ["BenchmarkResult", "masked_features", "run_benchmark"]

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
        sequences: per-sample record of the previous frames' predictions and GT (C-mAP,
            :mod:`~safemap_geo.lit.sequence_metrics`), else empty.
    """

    rows: list[dict[str, Any]] = field(default_factory=list)
    predictions: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    ground_truths: list[dict[str, Any]] = field(default_factory=list)
    keys: list[int] = field(default_factory=list)
    scenes: list[str] = field(default_factory=list)
    matches: dict[str, dict[str, Any]] = field(default_factory=dict)
    prev_T_ego: list[Any] = field(default_factory=list)
    sequences: list[Any] = field(default_factory=list)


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
    truth: bool = False,
) -> Iterable[tuple[list[str], torch.Tensor, torch.Tensor, PreviousFrame | None]]:
    """Conditions' inputs stacked into batches of at most ``max_samples`` samples, those with every view
    available apart from those with views missing (SafeMap takes another path for them): ``(names, pv, mask,
    previous frame)``. The features come from ``features`` (complete, blank) and ``before`` (the complete
    previous frame), one stack at a time; with ``truth`` (a model that reads the missing slots) every slot
    holds the complete features."""
    for complete in (True, False):
        group = [it for it in items if bool(it[1].all()) == complete]
        per = max(1, max_samples // max(1, group[0][1].shape[0])) if group else 1
        for start in range(0, len(group), per):
            part = group[start : start + per]
            mask = torch.cat([it[1] for it in part])
            previous = None
            if part[0][2] is not None:
                previous = _masked_previous(before, features[1], torch.cat([it[2] for it in part]))
            pv = masked_features(*features, torch.ones_like(mask) if truth else mask)
            yield [it[0] for it in part], pv, mask, previous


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


@dataclass(frozen=True)
class _Setting:
    """What every batch of one benchmark shares."""

    model: nn.Module
    abilities: Abilities
    camera_names: Sequence[str]
    grid: BevGrid
    top_k: int
    seed: int
    split: str
    corruption: Mapping[str, Any] | None
    condition_batch: int


def _check_arguments(
    conditions: Sequence[Condition], max_batches: int | None, condition_batch: int, abilities: Abilities
) -> None:
    if not conditions:
        raise ValueError("run_benchmark: no conditions")
    if abilities.reads_missing_views and any(c.kind not in _VIEW_KINDS for c in conditions):
        raise ValueError(
            "run_benchmark: a model that reads the missing views' true features (a G-PVR swap oracle) is "
            f"scored on view-dropping conditions only ({', '.join(_VIEW_KINDS)}), not corruptions"
        )
    if max_batches is not None and max_batches < 1:
        raise ValueError(f"eval.max_batches must be >= 1 or null, got {max_batches}")
    if int(condition_batch) < 1:
        raise ValueError(f"run_benchmark: condition_batch must be >= 1, got {condition_batch}")


def _record_samples(
    result: BenchmarkResult, batch: Mapping[str, Any], position: int, reads: int
) -> list[int]:
    """Add the batch's keys, scenes, previous poses (the frame the model reads) and GT to ``result``."""
    raw_keys = metrics.sample_keys(batch)
    keys = [k if isinstance(k, int) else position + i for i, k in enumerate(raw_keys)]
    result.keys.extend(keys)
    result.scenes.extend(metrics.sample_scenes(batch, keys))
    if "prev_T_ego" in batch:
        poses = torch.as_tensor(batch["prev_T_ego"])
        result.prev_T_ego.extend(poses[:, min(max(reads, 1), poses.shape[1]) - 1].double().cpu().numpy())
    result.ground_truths.extend(metrics.ground_truth(batch))
    return keys


def _masked(images: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    return images if mask is None else images * mask[:, :, None, None, None].to(images.dtype)


class _SharedBatch:
    """One batch's features, extracted once and shared by its conditions: the complete and blank views'
    (``features``) and the complete previous frame's (``before``, sequences)."""

    def __init__(self, run: _Setting, batch: Mapping[str, Any], images: torch.Tensor, base_mask) -> None:
        self.run, self.batch, self.images, self.base_mask = run, batch, images, base_mask
        self.features: tuple[torch.Tensor, torch.Tensor] | None = None
        self.before: PreviousFrame | None = None
        self.pending: list[_Pending] = []

    def extract(self) -> tuple[torch.Tensor, torch.Tensor]:
        if self.features is None:
            full = _masked(self.images, self.base_mask)
            self.run.model.validate(full)  # shapes, NaN / inf (masks are checked per condition)
            blank = torch.zeros_like(full[:1, :1])
            self.features = (self.run.model.extract_pv(full), self.run.model.extract_pv(blank))
        return self.features

    def previous_seen(self, prev: TemporalInputs) -> torch.Tensor:
        """The views of the previous frame a condition keeps; extracts the complete previous frame once."""
        if self.before is None:
            b, n = self.images.shape[0], len(self.run.camera_names)
            everything = torch.ones(b, n, dtype=torch.bool, device=self.images.device)
            complete = previous_inputs(self.batch, everything, persistent=False)
            self.before = self.run.model.previous_frame(complete, self.images)
        return self.run.model.previous_view_mask(prev.view_mask)


def _score_condition_inputs(
    run: _Setting, shared: _SharedBatch, cond: Condition, keys: list[int], result: BenchmarkResult
) -> None:
    """One condition of one batch: predicted now, or queued to run stacked from the shared features."""
    model, batch, base_mask = run.model, shared.batch, shared.base_mask
    imgs, mask = condition_inputs(
        cond, shared.images, run.camera_names, keys, seed=run.seed, split=run.split, corruption=run.corruption
    )
    if base_mask is not None:
        mask, imgs = mask & base_mask, _masked(imgs, base_mask)
    prev = previous_inputs(batch, mask, persistent=cond.persistent)
    share = run.abilities.shared_features
    if share and prev is not None and not run.abilities.previous_frame:
        prev = None  # a single-frame model on sequence data
    if not share or (prev is None and cond.kind not in _VIEW_KINDS):
        result.predictions[str(cond)].extend(_predict(model, imgs, mask, run.grid, run.top_k, batch, prev))
        return
    features = shared.extract()
    seen = None if prev is None else shared.previous_seen(prev)
    if cond.kind in _VIEW_KINDS:
        shared.pending.append((str(cond), mask, seen))
        return
    # a corruption of the current frame: its own features, the shared previous frame
    model.validate(imgs)
    previous = _masked_previous(shared.before, features[1], seen)
    pv = model.extract_pv(imgs)
    preds = _predict(model, None, mask, run.grid, run.top_k, batch, pv=pv, previous=previous)
    result.predictions[str(cond)].extend(preds)


def _run_pending(run: _Setting, shared: _SharedBatch, result: BenchmarkResult) -> None:
    """The queued view-dropping conditions of a batch, several per forward from the shared features."""
    if not shared.pending:
        return
    b = shared.images.shape[0]
    truth = run.abilities.reads_missing_views
    stacks = _stacked(shared.pending, max(run.condition_batch, b), shared.features, shared.before, truth)
    for names, pv, mask, previous in stacks:
        preds = _predict(run.model, None, mask, run.grid, run.top_k, shared.batch, pv=pv, previous=previous)
        for j, name in enumerate(names):
            result.predictions[name].extend(preds[j * b : (j + 1) * b])


def _score(
    result: BenchmarkResult,
    conditions: Sequence[Condition],
    class_names,
    keep_matches: bool,
    scoring: Scoring,
) -> None:
    """Every condition scored over all samples into ``result.rows`` (and its match record); C-mAP of the
    full condition when asked."""
    if not result.ground_truths:
        raise ValueError("run_benchmark: the data loader gave no samples")
    for cond in conditions:
        name = str(cond)
        scores = score_rows(
            result.predictions[name], result.ground_truths, class_names, scoring, keep_matches
        )
        if keep_matches:
            result.matches[name] = scores.pop("matches")
        n = len(result.ground_truths)
        result.rows.append({"condition": name, **scores, "num_samples": n})
        if name == "full" and "cmap" in scoring.also:
            cmap = cmap_of(
                result.sequences, result.predictions[name], result.ground_truths, class_names, scoring
            )
            result.rows[-1]["metrics"] = {**result.rows[-1].get("metrics", {}), "cmap": cmap}
        log.info("%-32s mAP %.4f", name, scores["mAP"])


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
    scoring: Scoring | None = None,
) -> BenchmarkResult:
    """Score ``model`` on every condition.

    Args:
        model: ``forward(images (B,N,3,H,W), view_mask (B,N) bool) -> dict`` with ``pred_logits`` (B,Q,C) and
            ``pred_points`` (B,Q,P,2) normalised; put in eval mode here. What else it can do (shared
            features, a previous frame) is what it declares (:mod:`~safemap_geo.models.abilities`).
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
        scoring: the metric, threshold set, map range and further metrics
            (:class:`~safemap_geo.lit.scoring.Scoring`; default: Chamfer AP, MapTR's thresholds).
    """
    abilities = abilities_of(model)
    _check_arguments(conditions, max_batches, condition_batch, abilities)
    model.eval()
    if device is None:
        p = next(model.parameters(), None)
        device = p.device if p is not None else torch.device("cpu")
    run = _Setting(model, abilities, camera_names, grid, top_k, seed, split, corruption, int(condition_batch))
    result = BenchmarkResult(predictions={str(c): [] for c in conditions})
    scoring = scoring or Scoring(window_label=range_label((grid.x_range, grid.y_range)))
    position = 0
    for bi, batch in enumerate(dataloader):
        if max_batches is not None and bi >= max_batches:
            break
        batch = ablate_previous(batch, previous_frame)
        images = batch["images"].to(device)
        base_mask = batch.get("view_mask")
        if base_mask is not None:
            base_mask = torch.as_tensor(base_mask, dtype=torch.bool, device=device)
        keys = _record_samples(result, batch, position, abilities.previous_frame)
        position += images.shape[0]
        if check_cmap(scoring.also, batch, conditions):
            preds = previous_predictions(model, batch, grid, top_k, device, abilities.previous_frame)
            result.sequences.extend(records_of(batch, preds))
        shared = _SharedBatch(run, batch, images, base_mask)
        for cond in conditions:
            _score_condition_inputs(run, shared, cond, keys, result)
        _run_pending(run, shared, result)
        release_free_memory()  # or heap fragmentation grows the process by ~0.7 MB per sample x corruption
        if (bi + 1) % 10 == 0:
            log.info("benchmark: %d samples x %d conditions", position, len(conditions))
    _score(result, conditions, class_names, keep_matches, scoring)
    return result
