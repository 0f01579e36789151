"""``MapLitModule``: training and validation of a MapTR-style vector map model with Lightning.

Training step: per-sample random view masking (:class:`ViewMasking`), the model on the complete images plus
``view_mask``, MapTR's set losses (``MapCriterion``, which adds the model's ``aux_losses``). Validation: every
view available; predictions decoded (sigmoid top-k, normalised -> metres) and kept; at the epoch end the
Chamfer AP of the whole validation set is logged as ``val/mAP`` and ``val/AP_<class>``.

DDP: each rank decodes its shard of the validation set; at the epoch end the per-sample predictions and GT
are all-gathered (``torch.distributed.all_gather_object``), duplicates that the distributed sampler pads in
are dropped by sample index, and every rank scores the identical full set, so ``val/mAP`` is the
single-process value and equal on every rank (the checkpoint callback monitors it on each).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import lightning.pytorch as pl
import torch
from torch import nn

from safemap_geo.geometry.bev_grid import BevGrid
from safemap_geo.geometry.checks import check_rig_grid
from safemap_geo.lit import metrics
from safemap_geo.lit.view_masking import ViewMasking, previous_inputs
from safemap_geo.utils.logging import get_logger
from safemap_geo.utils.seeding import get_rng_states, set_rng_states

__all__ = ["MapLitModule"]

log = get_logger("safemap_geo.lit.module")


def _as_list(obj: Any) -> list[Any]:
    if obj is None:
        return []
    return list(obj) if isinstance(obj, list | tuple) else [obj]


def _gather_objects(obj: Any) -> list[Any]:
    """``[obj]`` of every rank (just ``[obj]`` outside of torch.distributed)."""
    if not (torch.distributed.is_available() and torch.distributed.is_initialized()):
        return [obj]
    out: list[Any] = [None] * torch.distributed.get_world_size()
    torch.distributed.all_gather_object(out, obj)
    return out


def _batch_mask(batch: Mapping[str, Any]) -> torch.Tensor:
    """The batch's own view mask (B, N) bool (all True when the data set gives none)."""
    images = batch["images"]
    mask = batch.get("view_mask")
    if mask is None:
        return torch.ones(images.shape[:2], dtype=torch.bool, device=images.device)
    return torch.as_tensor(mask, dtype=torch.bool, device=images.device)


class MapLitModule(pl.LightningModule):
    """Lightning wrapper of a map model (``MapTRLite`` / ``SafeMap``).

    Args:
        model: ``forward(images (B,N,3,H,W), view_mask (B,N) bool) -> dict`` (docs/ARCHITECTURE.md).
        criterion: ``(outputs, targets) -> dict`` of weighted losses with their sum under ``loss``.
        optimizer: partial ``(params) -> Optimizer`` (e.g. ``torch.optim.AdamW`` with lr and weight decay).
        scheduler: partial ``(optimizer, total_steps) -> LRScheduler`` stepped every optimiser step, or None.
        grid: the BEV window (targets normalisation, predictions back to metres).
        num_pts: P points per vector in the targets.
        top_k: predictions kept per sample at validation (MapTR: 50).
        view_masking: ``{prob, k, seed}`` of training-time random view masking (None: off).
        backbone_lr_mult: learning-rate multiplier of parameters under ``backbone_prefixes`` (1: the backbone
            trains from scratch here; MapTR uses 0.1 for an ImageNet-pretrained backbone).
        backbone_prefixes: parameter-name prefixes (within ``model``) of the image backbone.
        lr_mults: more learning-rate groups, ``{prefix: multiplier}`` over parameter names within ``model``
            (e.g. ``{"gpvr": 10.0}`` for freshly initialised G-PVR when fine-tuning a baseline); a name takes
            the longest matching prefix, backbone prefixes included.
        class_names: names of the classes, in label order (for the logged per-class APs).
        run_config: the resolved run configuration (plain containers), saved in every checkpoint under
            ``"run_config"`` so ``safemap-eval`` can rebuild the model.
        nonfinite_loss: ``error`` (default): a NaN/inf training loss stops training with a
            ``FloatingPointError`` naming the step and the loss terms; ``skip``: the batch is skipped (no
            optimiser step) and counted in ``train/nonfinite_skipped`` (kept across resumes).
    """

    def __init__(
        self,
        model: nn.Module,
        criterion: nn.Module,
        optimizer: Callable[..., torch.optim.Optimizer],
        scheduler: Callable[..., Any] | None,
        grid: BevGrid,
        num_pts: int = 20,
        top_k: int = 50,
        view_masking: Mapping[str, Any] | ViewMasking | None = None,
        backbone_lr_mult: float = 1.0,
        backbone_prefixes: Sequence[str] = ("backbone",),
        lr_mults: Mapping[str, float] | None = None,
        class_names: Sequence[str] = metrics.CLASS_NAMES,
        run_config: Mapping[str, Any] | None = None,
        nonfinite_loss: str = "error",
    ) -> None:
        super().__init__()
        check_rig_grid(grid=grid, owner="MapLitModule")
        if int(num_pts) < 2:
            raise ValueError(f"module.num_pts must be >= 2, got {num_pts}")
        if int(top_k) < 1:
            raise ValueError(f"module.top_k must be >= 1, got {top_k}")
        if not float(backbone_lr_mult) >= 0.0:
            raise ValueError(f"module.backbone_lr_mult must be >= 0, got {backbone_lr_mult}")
        lr_mults = {str(k): v for k, v in dict(lr_mults or {}).items()}
        for prefix, mult in lr_mults.items():
            if (
                not prefix
                or not isinstance(mult, int | float)
                or isinstance(mult, bool)
                or not float(mult) >= 0.0
            ):
                raise ValueError(
                    f"module.lr_mults: need non-empty prefix -> multiplier >= 0, got {prefix!r}: {mult!r}"
                )
        if nonfinite_loss not in ("error", "skip"):
            raise ValueError(f"module.nonfinite_loss must be 'error' or 'skip', got {nonfinite_loss!r}")
        model_pts = getattr(model, "num_pts", None)
        if model_pts is not None and int(model_pts) != int(num_pts):
            raise ValueError(f"module.num_pts={num_pts} but the model predicts {model_pts} points per vector")
        self.model = model
        self.criterion = criterion
        self.optimizer_factory = optimizer
        self.scheduler_factory = scheduler
        self.grid = grid
        self.num_pts = int(num_pts)
        self.top_k = int(top_k)
        if view_masking is None:
            view_masking = ViewMasking()
        elif not isinstance(view_masking, ViewMasking):
            vm = dict(view_masking)
            unknown = set(vm) - {"prob", "k", "seed", "persistent"}
            if unknown:
                raise ValueError(
                    f"module.view_masking: unknown keys {sorted(unknown)}; known: prob, k, seed, persistent"
                )
            view_masking = ViewMasking(**vm)
        self.view_masking = view_masking
        self.backbone_lr_mult = float(backbone_lr_mult)
        self.backbone_prefixes = tuple(str(p) for p in backbone_prefixes)
        self.lr_mults = {k: float(v) for k, v in lr_mults.items()}
        self.class_names = tuple(class_names)
        self.run_config = dict(run_config) if run_config is not None else None
        self._val_records: list[dict[str, Any]] = []
        self._rng_to_restore: dict[str, Any] | None = None
        self.nonfinite_loss = nonfinite_loss
        self.nonfinite_skipped = 0

    # ------------------------------------------------------------------ steps
    def forward(
        self, images: torch.Tensor, view_mask: torch.Tensor | None = None, **calibration: Any
    ) -> dict[str, Any]:
        return self.model(images, view_mask=view_mask, **calibration)

    def _run(
        self, batch: Mapping[str, Any], images: torch.Tensor, view_mask: torch.Tensor, persistent: bool
    ) -> dict:
        """The model's outputs with the batch's calibration; a sequence batch's previous frames go in as
        ``prev`` (their masks persistent or not)."""
        calibration = metrics.calibration_inputs(batch, self.device)
        prev = previous_inputs(batch, view_mask, persistent)
        if prev is None:
            return self.model(images, view_mask=view_mask, **calibration)
        return self.model(images, view_mask=view_mask, prev=prev, **calibration)

    def _targets(
        self, batch: Mapping[str, Any], outputs: Mapping[str, Any] | None = None
    ) -> list[dict[str, torch.Tensor]]:
        """The criterion's targets of a batch; with ``pv_seg`` in ``outputs`` and a criterion that weighs the
        PV segmentation loss, each target also gets its ``pv_seg`` masks (N, C, h, w)."""
        from safemap_geo.models import build_targets

        targets = build_targets(
            batch["gt_pts"],
            batch["gt_labels"],
            self.grid,
            self.num_pts,
            device=self.device,
            num_classes=len(self.class_names),
        )
        if batch.get("depth") is not None:  # (B, N, h_d, w_d) depth targets of the data
            for t, d in zip(targets, torch.as_tensor(batch["depth"]).to(self.device)):
                t["depth"] = d
        if outputs is not None and outputs.get("pv_seg") is not None and self._needs_pv_targets():
            masks = self._pv_targets(batch, tuple(outputs["pv_seg"].shape[-2:]))
            for target, mask in zip(targets, masks):
                target["pv_seg"] = mask
        return targets

    def _needs_pv_targets(self) -> bool:
        return float(getattr(self.criterion, "weight_pv_seg", 0.0)) > 0

    def _pv_targets(self, batch: Mapping[str, Any], feature_size: tuple[int, int]) -> torch.Tensor:
        """PV segmentation masks (B, N, C, h, w) of the batch's GT, drawn with its per-sample calibration (the
        model's rig when the batch carries none)."""
        from safemap_geo.models.pv_targets import build_pv_targets

        images = batch["images"]
        calibration = metrics.calibration_inputs(batch)
        if not calibration:
            rig = self.model.rig
            b = images.shape[0]
            calibration = {
                "intrinsics": rig.intrinsics[None].expand(b, -1, -1, -1),
                "ego_T_cam": rig.ego_T_cam[None].expand(b, -1, -1, -1),
            }
        return build_pv_targets(
            batch["gt_pts"],
            batch["gt_labels"],
            calibration["intrinsics"],
            calibration["ego_T_cam"],
            tuple(images.shape[-2:]),
            feature_size,
            num_classes=len(self.class_names),
            device=self.device,
        )

    def training_step(self, batch: Mapping[str, Any], batch_idx: int) -> torch.Tensor | None:
        images = batch["images"]
        b, n = images.shape[:2]
        keys = metrics.sample_keys(batch, fallback_offset=(self.global_step, self.global_rank))
        view_mask = self.view_masking(n, self.current_epoch, keys, device=images.device) & _batch_mask(batch)
        outputs = self._run(batch, images, view_mask, self.view_masking.persistent)
        losses = self.criterion(outputs, self._targets(batch, outputs))
        loss = losses["loss"]
        finite = bool(torch.isfinite(loss))
        if self._trainer is not None:  # every rank skips, or none (DDP)
            finite = bool(self.trainer.strategy.reduce_boolean_decision(finite, all=True))
        if not finite:
            terms = {k: float(v.detach()) for k, v in losses.items() if "." not in k}
            bad = [k for k, v in terms.items() if not torch.isfinite(torch.tensor(v))]
            message = (
                f"non-finite training loss at global step {self.global_step} (batch {batch_idx}): "
                f"{', '.join(bad) or 'on another rank'} not finite; terms: "
                + ", ".join(f"{k}={v:.4g}" for k, v in terms.items())
            )
            if self.nonfinite_loss == "error":
                raise FloatingPointError(message + "; module.nonfinite_loss=skip skips such batches")
            self.nonfinite_skipped += 1
            log.warning("%s; skipped (%d so far)", message, self.nonfinite_skipped)
            self.log("train/nonfinite_skipped", float(self.nonfinite_skipped), batch_size=b)
            return None
        if self.nonfinite_loss == "skip":
            self.log("train/nonfinite_skipped", float(self.nonfinite_skipped), batch_size=b)
        self.log("train/loss", loss, prog_bar=True, batch_size=b)
        self.log_dict(
            {f"train/{k}": v.detach() for k, v in losses.items() if k != "loss" and "." not in k},
            batch_size=b,
        )
        if self.view_masking.enabled:
            self.log("train/views_dropped", (~view_mask).sum(dim=1).float().mean(), batch_size=b)
        return loss

    def on_validation_epoch_start(self) -> None:
        self._val_records = []

    def validation_step(self, batch: Mapping[str, Any], batch_idx: int) -> None:
        images = batch["images"]
        b, n = images.shape[:2]
        view_mask = _batch_mask(batch)
        outputs = self._run(batch, images, view_mask, True)
        losses = self.criterion(outputs, self._targets(batch, outputs))
        self.log("val/loss", losses["loss"], sync_dist=True, batch_size=b)
        preds = metrics.decode_outputs(outputs, self.grid, self.top_k)
        gts = metrics.ground_truth(batch)
        keys = metrics.sample_keys(batch, fallback_offset=("val", self.global_rank, batch_idx))
        for key, p, g in zip(keys, preds, gts):
            self._val_records.append({"key": key, "pred": p, "gt": g})

    def on_validation_epoch_end(self) -> None:
        records = [r for part in _gather_objects(self._val_records) for r in part]
        self._val_records = []
        if not records:
            return
        unique: dict[Any, dict[str, Any]] = {}
        for r in records:
            unique.setdefault(r["key"], r)
        ordered = [unique[k] for k in sorted(unique, key=repr)]
        self.val_samples = ordered[:8]  # the first samples' {key, pred, gt}, for the BEV picture callback
        result = metrics.score([r["pred"] for r in ordered], [r["gt"] for r in ordered], self.class_names)
        self.log("val/mAP", float(result["mAP"]), prog_bar=True, sync_dist=True)
        for name, ap in result["AP"].items():
            self.log(f"val/AP_{name}", float(ap), sync_dist=True)

    # ------------------------------------------------------------------ optimisation
    def parameter_groups(self) -> list[dict[str, Any]]:
        """Learning-rate groups: ``head`` (multiplier 1), ``backbone`` (``backbone_lr_mult``) and one per
        ``lr_mults`` prefix (named by the prefix); each parameter goes to its longest matching prefix."""
        mults = {p: ("backbone", self.backbone_lr_mult) for p in self.backbone_prefixes}
        mults.update({p: (p, m) for p, m in self.lr_mults.items()})
        order = sorted(mults, key=len, reverse=True)
        members: dict[str, tuple[float, list[nn.Parameter]]] = {"head": (1.0, [])}
        for name, p in self.model.named_parameters():
            if not p.requires_grad:
                continue
            prefix = next((q for q in order if name.startswith(q)), None)
            group, mult = mults[prefix] if prefix is not None else ("head", 1.0)
            members.setdefault(group, (mult, []))[1].append(p)
        groups = [{"params": ps, "lr_mult": m, "name": g} for g, (m, ps) in members.items() if ps]
        if not groups:
            raise ValueError("MapLitModule: the model has no trainable parameters")
        unused = [p for p in self.lr_mults if p not in {g["name"] for g in groups}]
        if unused:
            raise ValueError(f"module.lr_mults: no trainable parameter of the model starts with {unused}")
        return groups

    def configure_optimizers(self) -> Any:
        groups = self.parameter_groups()
        optimizer = self.optimizer_factory([{k: v for k, v in g.items() if k != "lr_mult"} for g in groups])
        for group, spec in zip(optimizer.param_groups, groups):
            group["lr"] = group["lr"] * spec["lr_mult"]
            group["initial_lr"] = group["lr"]
        if self.scheduler_factory is None:
            return optimizer
        total = int(self.trainer.estimated_stepping_batches) if self._trainer is not None else 1
        scheduler = self.scheduler_factory(optimizer, total_steps=max(total, 1))
        return {
            "optimizer": optimizer,
            "lr_scheduler": {"scheduler": scheduler, "interval": "step", "frequency": 1},
        }

    def on_train_start(self) -> None:
        """Give a resumed run's schedule the length of this run (a resume with more steps stretches it)."""
        if self._trainer is None or self.scheduler_factory is None:
            return
        total = max(int(self.trainer.estimated_stepping_batches), 1)
        for scheduler in _as_list(self.lr_schedulers()):
            for fn in getattr(scheduler, "lr_lambdas", ()):
                if hasattr(fn, "total_steps") and int(fn.total_steps) != total:
                    log.warning(
                        "scheduler: the checkpoint's schedule spans %d steps, this run %d; continuing with "
                        "%d (the curve changes from step %d on)",
                        fn.total_steps,
                        total,
                        total,
                        self.global_step,
                    )
                    fn.total_steps = total

    def on_train_batch_start(self, batch: Any, batch_idx: int) -> None:
        # a resumed run continues the global random streams from the save point (dropout, SDPA dropout, ...)
        if self._rng_to_restore is not None:
            set_rng_states(self._rng_to_restore)
            self._rng_to_restore = None

    # ------------------------------------------------------------------ checkpoints
    def _generators(self) -> dict[str, torch.Generator]:
        """Every ``torch.Generator`` held by a submodule (e.g. G-PVR's sampler), by ``module.attribute``."""
        return {
            f"{name}.{attr}" if name else attr: value
            for name, mod in self.named_modules()
            for attr, value in vars(mod).items()
            if isinstance(value, torch.Generator)
        }

    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        if self.run_config is not None:
            checkpoint["run_config"] = self.run_config
        checkpoint["rng_states"] = get_rng_states()
        checkpoint["nonfinite_skipped"] = self.nonfinite_skipped
        checkpoint["generator_states"] = {k: g.get_state() for k, g in self._generators().items()}

    def on_load_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        self._rng_to_restore = checkpoint.get("rng_states")
        self.nonfinite_skipped = int(checkpoint.get("nonfinite_skipped", 0))
        generators = self._generators()
        for key, state in (checkpoint.get("generator_states") or {}).items():
            if key in generators:
                generators[key].set_state(state)
