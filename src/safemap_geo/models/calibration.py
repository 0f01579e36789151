"""Per-sample camera calibration of a batch: fingerprints, rigs and a bounded LRU for geometry caches.

Real data sets have one calibration per log (nuScenes) or per log and camera (Argoverse 2), so a batch may
hold several rigs. A model is built for one rig (its cameras, image size and a default calibration); a batch
passes ``intrinsics`` (B, N, 3, 3) and ``ego_T_cam`` (B, N, 4, 4) and every geometric step (lifting, G-PVR's
rays and ray sampler) uses each sample's own calibration. Geometry is cached per distinct calibration,
keyed by a fingerprint of its values (:func:`calibration_fingerprints`), in a bounded :class:`LRUCache`; a
batch whose calibration equals the model's rig takes the model's construction-time path unchanged.
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Any, NamedTuple

import torch

from safemap_geo.geometry.rig import CameraRig

__all__ = ["BatchCalibration", "LRUCache", "batch_calibration", "calibration_fingerprints", "rig_fingerprint"]


class LRUCache:
    """A bounded least-recently-used mapping ``key -> value`` with a build-on-miss ``get``.

    Args:
        maxsize: entries kept (>= 1); the least recently used one is dropped beyond it.
    """

    def __init__(self, maxsize: int = 32) -> None:
        if int(maxsize) < 1:
            raise ValueError(f"LRUCache: maxsize must be >= 1, got {maxsize}")
        self.maxsize = int(maxsize)
        self._data: OrderedDict[Hashable, Any] = OrderedDict()

    def get(self, key: Hashable, build: Callable[[], Any]) -> Any:
        """The value of ``key``, built with ``build()`` and stored on a miss."""
        if key in self._data:
            self._data.move_to_end(key)
            return self._data[key]
        value = build()
        self._data[key] = value
        while len(self._data) > self.maxsize:
            self._data.popitem(last=False)
        return value

    def clear(self) -> None:
        self._data.clear()

    def __len__(self) -> int:
        return len(self._data)

    def __contains__(self, key: Hashable) -> bool:
        return key in self._data


def calibration_fingerprints(intrinsics: torch.Tensor, ego_T_cam: torch.Tensor) -> list[str]:
    """One short hash per sample of its calibration values (float32), for cache keys.

    Args:
        intrinsics: (B, N, 3, 3).
        ego_T_cam: (B, N, 4, 4).

    Returns:
        B strings; equal calibrations (to float32) give equal strings.
    """
    b = intrinsics.shape[0]
    flat = torch.cat([intrinsics.reshape(b, -1), ego_T_cam.reshape(b, -1)], dim=1)
    rows = flat.detach().to(device="cpu", dtype=torch.float32).contiguous().numpy()
    return [hashlib.sha1(row.tobytes()).hexdigest()[:16] for row in rows]


def rig_fingerprint(rig: CameraRig) -> str:
    """The fingerprint :func:`calibration_fingerprints` gives a batch carrying ``rig``'s calibration."""
    return calibration_fingerprints(rig.intrinsics[None], rig.ego_T_cam[None])[0]


class BatchCalibration(NamedTuple):
    """The calibrations of a batch.

    Attributes:
        keys: B fingerprints, one per sample.
        rigs: fingerprint -> :class:`CameraRig` (the model's cameras and image size, the sample's
            calibration).
    """

    keys: tuple[str, ...]
    rigs: dict[str, CameraRig]

    def groups(self) -> list[tuple[str, list[int]]]:
        """``[(fingerprint, sample indices)]`` in order of first appearance."""
        out: dict[str, list[int]] = {}
        for i, k in enumerate(self.keys):
            out.setdefault(k, []).append(i)
        return list(out.items())

    def subset(self, index: torch.Tensor | list[int]) -> BatchCalibration:
        """The calibrations of the samples ``index``."""
        idx = index.tolist() if isinstance(index, torch.Tensor) else list(index)
        keys = tuple(self.keys[i] for i in idx)
        return BatchCalibration(keys, {k: self.rigs[k] for k in set(keys)})

    def uniform(self) -> str | None:
        """The fingerprint shared by every sample, or None when the batch mixes calibrations."""
        return self.keys[0] if len(set(self.keys)) == 1 else None


def batch_calibration(
    rig: CameraRig,
    intrinsics: torch.Tensor | None,
    ego_T_cam: torch.Tensor | None,
    batch: int,
    rigs: LRUCache | None = None,
) -> BatchCalibration | None:
    """Check a batch's calibration against the model's rig and describe it; None when none is given.

    Args:
        rig: the model's rig (camera names and image size; its calibration is the default).
        intrinsics: (B, N, 3, 3) for images of ``rig.image_size``, or None.
        ego_T_cam: (B, N, 4, 4) camera-to-ego, or None.
        batch: B.
        rigs: an LRU of fingerprint -> rig, so a calibration seen before is not validated again.

    Raises:
        ValueError: one of the two given without the other, a wrong shape, NaN / inf, or a calibration that
            is not a valid rig (the :class:`CameraRig` message names the camera).
    """
    if intrinsics is None and ego_T_cam is None:
        return None
    if intrinsics is None or ego_T_cam is None:
        raise ValueError("intrinsics and ego_T_cam must be given together (or neither)")
    n = len(rig)
    for name, t, shape in (("intrinsics", intrinsics, (3, 3)), ("ego_T_cam", ego_T_cam, (4, 4))):
        if not isinstance(t, torch.Tensor) or tuple(t.shape) != (batch, n, *shape):
            got = tuple(t.shape) if isinstance(t, torch.Tensor) else type(t).__name__
            raise ValueError(
                f"{name} must have shape (B, N, {shape[0]}, {shape[1]}) = ({batch}, {n}, {shape[0]}, "
                f"{shape[1]}), got {got}"
            )
        if not t.is_floating_point() or not bool(torch.isfinite(t).all()):
            raise ValueError(f"{name} must be finite floating-point values")
    keys = calibration_fingerprints(intrinsics, ego_T_cam)
    found: dict[str, CameraRig] = {}
    for i, k in enumerate(keys):
        if k in found:
            continue

        def build(i: int = i) -> CameraRig:
            K = intrinsics[i].detach().to(device="cpu", dtype=torch.float64)
            T = ego_T_cam[i].detach().to(device="cpu", dtype=torch.float64)
            return CameraRig(rig.names, K, T, rig.image_size)

        found[k] = rigs.get(k, build) if rigs is not None else build()
    return BatchCalibration(tuple(keys), found)
