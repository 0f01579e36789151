"""Initialising a SafeMap or a MapTRLite from a baseline's weights (``model.init_from``)."""

from __future__ import annotations

from collections.abc import Mapping

import torch

from safemap_geo.models.maptr import TRAINING_ONLY_PREFIXES, MapTRLite

__all__ = ["SAFEMAP_OWN_PREFIXES", "load_baseline_state"]

#: parameters a baseline does not have: G-PVR, the evidence lift (``gpvr.lift``), BEV temporal fusion
SAFEMAP_OWN_PREFIXES = ("gpvr.", "evidence.", "temporal.")


def load_baseline_state(
    model: MapTRLite, state: Mapping[str, torch.Tensor], source: str = "init_from", prefix: str = "model."
) -> dict[str, list[str]]:
    """Initialise ``model`` (a SafeMap or MapTRLite) from a baseline's state dict.

    ``state`` holds the network's tensors, with or without ``prefix`` (``model.`` in a ``MapLitModule``'s
    state dict). Every MapTRLite parameter and buffer must be present with its shape (strict for the base).
    Parameters ``state`` does not have are allowed only under :data:`SAFEMAP_OWN_PREFIXES` (G-PVR, the
    evidence lift, BEV temporal fusion) and :data:`~safemap_geo.models.maptr.TRAINING_ONLY_PREFIXES` (the
    one-to-many queries, the dense auxiliary heads); they stay freshly initialised. Training-only entries of
    ``state`` the model has no place for are dropped. A SafeMap's own entries (``gpvr.*``, ``evidence.*``)
    are loaded too. Reading a checkpoint file: :func:`safemap_geo.lit.checkpoint.load_baseline_weights`.

    Args:
        source: what ``state`` came from, named in the errors.

    Returns:
        ``{"missing": [...], "loaded": [...]}`` key lists.

    Raises:
        ValueError: not a mapping of tensors, a base key missing, unexpected keys, or a shape mismatch.
    """
    if not isinstance(state, Mapping) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise ValueError(f"{source}: neither a Lightning checkpoint nor a state dict of tensors")
    if prefix and any(k.startswith(prefix) for k in state):
        state = {k[len(prefix) :]: v for k, v in state.items() if k.startswith(prefix)}
    own = model.state_dict()
    # training-only parameters (the one-to-many queries, the dense auxiliary heads) of either side are not
    # needed by the other: dropped from the state, or left freshly initialised in the model
    state = {k: v for k, v in state.items() if k in own or not k.startswith(TRAINING_ONLY_PREFIXES)}
    unexpected = sorted(k for k in state if k not in own)
    if unexpected:
        raise ValueError(
            f"{source}: keys not in the model: {unexpected[:5]}{' ...' if len(unexpected) > 5 else ''}"
        )
    missing = sorted(k for k in own if k not in state)
    base_missing = [k for k in missing if not k.startswith((*SAFEMAP_OWN_PREFIXES, *TRAINING_ONLY_PREFIXES))]
    if base_missing:
        raise ValueError(
            f"{source}: baseline keys missing from the checkpoint: {base_missing[:5]}"
            f"{' ...' if len(base_missing) > 5 else ''}"
        )
    bad = [k for k, v in state.items() if tuple(v.shape) != tuple(own[k].shape)]
    if bad:
        k = bad[0]
        raise ValueError(
            f"{source}: shape mismatch for {k}: checkpoint {tuple(state[k].shape)}, "
            f"model {tuple(own[k].shape)} (was the baseline built with other sizes?)"
        )
    model.load_state_dict(state, strict=False)
    return {"missing": missing, "loaded": sorted(state)}
