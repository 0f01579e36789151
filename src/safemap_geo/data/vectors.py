"""Vector helpers for map instances: fixed-number resampling and permutation-equivalent target sets.

Conventions: an instance is a (P, 2) array of ego-frame points in metres (x forward, y left). A *closed ring*
(a pedestrian crossing) repeats its first point at the end (``pts[0] == pts[-1]``); a *polyline* (divider,
boundary) does not. These follow MapTR's rules:

- a polyline is equivalent under reversal, so its target set holds both directions (S = 2);
- a closed ring of ``num`` points (first == last) is equivalent under every cyclic shift of its ``num - 1``
  distinct vertices, in both directions, so S = 2 (num - 1).

All functions accept numpy arrays or torch tensors and return the same kind (torch keeps device and dtype).
"""

from __future__ import annotations

import numpy as np
import torch

__all__ = ["resample_polyline", "is_closed", "permutation_set", "polyline_length"]

ArrayLike = np.ndarray | torch.Tensor


def _as_numpy(pts: ArrayLike, name: str = "pts") -> np.ndarray:
    if isinstance(pts, torch.Tensor):
        arr = pts.detach().cpu().double().numpy()
    else:
        try:
            arr = np.asarray(pts, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"{name} must be a numeric (P, 2) array, got {type(pts).__name__}") from None
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name} must have shape (P, 2), got {tuple(arr.shape)}")
    if arr.shape[0] < 2:
        raise ValueError(f"{name} needs at least 2 points, got {arr.shape[0]}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} contains NaN or inf")
    return arr


def _like(out: np.ndarray, ref: ArrayLike) -> ArrayLike:
    if isinstance(ref, torch.Tensor):
        dtype = ref.dtype if ref.is_floating_point() else torch.get_default_dtype()
        return torch.as_tensor(out, dtype=dtype, device=ref.device)
    dtype = ref.dtype if isinstance(ref, np.ndarray) and np.issubdtype(ref.dtype, np.floating) else np.float64
    return out.astype(dtype, copy=False)


def is_closed(pts: ArrayLike, atol: float = 1e-4) -> bool:
    """Whether an instance is a closed ring: first and last point coincide (within ``atol`` metres).

    Args:
        pts: points (P, 2), P >= 2.
        atol: tolerance in metres.
    """
    arr = _as_numpy(pts)
    return arr.shape[0] >= 4 and bool(np.all(np.abs(arr[0] - arr[-1]) <= atol))


def polyline_length(pts: ArrayLike) -> float:
    """Total length (metres) of a polyline (P, 2)."""
    arr = _as_numpy(pts)
    return float(np.linalg.norm(np.diff(arr, axis=0), axis=1).sum())


def resample_polyline(pts: ArrayLike, num: int = 20) -> ArrayLike:
    """Resample a polyline or closed ring to ``num`` points evenly spaced by arc length.

    The first and last points are kept, so a closed ring stays closed (its last point equals its first).
    Zero-length segments (duplicate points) are ignored; a degenerate instance (all points equal) becomes
    ``num`` copies of that point.

    Args:
        pts: points (P, 2), P >= 2.
        num: number of output points, >= 2.

    Returns:
        (num, 2), same kind (numpy / torch) as ``pts``.
    """
    if int(num) != num or num < 2:
        raise ValueError(f"num must be an integer >= 2, got {num!r}")
    arr = _as_numpy(pts)
    seg = np.linalg.norm(np.diff(arr, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    total = cum[-1]
    if total <= 0:
        return _like(np.repeat(arr[:1], int(num), axis=0), pts)
    keep = np.concatenate([[True], seg > 0])
    cum_k, arr_k = cum[keep], arr[keep]
    t = np.linspace(0.0, total, int(num))
    out = np.stack([np.interp(t, cum_k, arr_k[:, 0]), np.interp(t, cum_k, arr_k[:, 1])], axis=1)
    out[0], out[-1] = arr[0], arr[-1]
    return _like(out, pts)


def permutation_set(pts: ArrayLike, closed: bool | None = None) -> ArrayLike:
    """All point orderings that describe the same instance (MapTR's permutation-equivalent targets).

    Args:
        pts: fixed-number points (num, 2), e.g. from :func:`resample_polyline`.
        closed: treat as a closed ring; default :func:`is_closed`.

    Returns:
        (S, num, 2): for a polyline S = 2 (as given, reversed); for a closed ring S = 2 (num - 1): every
        cyclic shift of the ``num - 1`` distinct vertices, each re-closed, then the same shifts of the
        reversed ring. Entry 0 is always ``pts`` itself.
    """
    arr = _as_numpy(pts)
    if closed is None:
        closed = is_closed(arr)
    if not closed:
        out = np.stack([arr, arr[::-1]], axis=0)
        return _like(out, pts)
    ring = arr[:-1]  # distinct vertices (num - 1)
    m = ring.shape[0]
    idx = (np.arange(m)[:, None] + np.arange(m)[None, :]) % m  # (m shifts, m)
    forward = ring[idx]
    backward = ring[::-1][idx]
    both = np.concatenate([forward, backward], axis=0)  # (2m, m, 2)
    both = np.concatenate([both, both[:, :1]], axis=1)  # re-close
    return _like(both, pts)
