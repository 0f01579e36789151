"""The panoramic perspective view (PPV) of G-PVR: the available views' PV features side by side.

For a missing camera ``m`` and the ``N_a`` available cameras of a rig, the panorama is the 360-degree ring
of the available feature maps, unrolled so that its seam with ``m`` sits at the centre:

- the ring order (``rig.ring_order()``, left to right = descending azimuth) of the available cameras is
  walked clockwise from ``m``: ``R1, R2, ..., L2, L1`` where ``R1`` is the first available camera to the
  right of ``m`` and ``L1`` the first to its left (a missing neighbour is skipped, so the next available
  camera on that side takes its place);
- the ``N_a * w`` columns of that walk are rolled so that ``L1``'s last column is just left of the centre and
  ``R1``'s first column is the centre column ``T // 2`` (``T = N_a * w``), i.e. the boundary between the two
  neighbours is the edge coordinate ``T // 2`` (``= N_a * w / 2`` whenever ``N_a * w`` is even);
- the other available views follow outwards in ring order (``L2`` left of ``L1``, ``R2`` right of ``R1``,
  ...), hence by angular distance from ``m``; image edges that abut in the world abut in the panorama.

Unrolling the ring (rather than placing whole cameras) keeps the two neighbours exactly at the centre when
``N_a`` is odd (nuScenes with one view missing: ``N_a = 5``): the camera farthest round the ring from ``m``
is then cut at the panorama border, its halves at the two outer ends, which is where a cylindrical
panorama centred on ``m`` would cut it too. So the paper's ``p_x ~ N(N_a * w / 2, sigma^2)`` is centred on
the seam between the neighbours for every ``N_a``.

Coordinates: panorama columns are integers ``0 .. T - 1``; continuous positions are *edge* coordinates
``x in [0, T]`` (column ``c`` spans ``[c, c + 1]``, its centre at ``c + 0.5``) and normalised positions
``x / T in [0, 1]``, which map to ``grid_sample`` coordinates ``2 x / T - 1`` with ``align_corners=False``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch

from safemap_geo.geometry.checks import check_rig_grid
from safemap_geo.geometry.rig import CameraRig

__all__ = ["PanoramaLayout", "panorama_layout", "build_panorama", "panorama_index"]


@dataclass(frozen=True)
class PanoramaLayout:
    """Where each panorama column comes from, for one missing camera and one set of available cameras.

    Attributes:
        missing: index (into ``rig.names``) of the camera to reconstruct.
        ring: indices of the available cameras in the clockwise walk from ``missing``: ``(R1, ..., L1)``.
        width: ``w``, feature columns per camera.
        camera: (T,) long, rig index of the camera each panorama column comes from, ``T = len(ring) * w``.
        column: (T,) long, the column of that camera's feature map.
    """

    missing: int
    ring: tuple[int, ...]
    width: int
    camera: torch.Tensor
    column: torch.Tensor

    def __post_init__(self) -> None:
        object.__setattr__(self, "_flat", self.camera * self.width + self.column)

    @property
    def num_available(self) -> int:
        """``N_a``."""
        return len(self.ring)

    @property
    def total_width(self) -> int:
        """``T = N_a * w`` panorama columns."""
        return len(self.ring) * self.width

    @property
    def centre(self) -> int:
        """Edge coordinate of the seam between the left and right neighbours: ``T // 2``."""
        return self.total_width // 2

    def flat_index(self) -> torch.Tensor:
        """(T,) long index ``camera * w + column`` into a per-camera ``(N * w)`` column axis."""
        return self._flat

    def to_panorama_x(self, camera: torch.Tensor, x_frac: torch.Tensor) -> torch.Tensor:
        """Normalised panorama x of points given by camera and horizontal position inside its image.

        Args:
            camera: (M,) long rig indices; each must be one of ``ring``.
            x_frac: (M,) position inside that camera's image as a fraction of its width, ``0`` = left edge,
                ``1`` = right edge (pixel ``u`` of a width-``W`` image: ``(u + 0.5) / W``).

        Returns:
            (M,) normalised panorama x in ``[0, 1]`` (edge coordinate / ``T``).
        """
        if camera.shape != x_frac.shape or camera.ndim != 1:
            raise ValueError(
                f"to_panorama_x: camera and x_frac must both have shape (M,), got {tuple(camera.shape)} and "
                f"{tuple(x_frac.shape)}"
            )
        ring = torch.tensor(self.ring, dtype=torch.long, device=camera.device)
        match = camera[:, None] == ring[None, :]  # (M, N_a)
        if not bool(match.any(dim=1).all()):
            raise ValueError(f"to_panorama_x: camera not in the panorama; its cameras are {self.ring}")
        pos = match.long().argmax(dim=1)
        w, t = self.width, self.total_width
        ring_x = pos.to(x_frac.dtype) * w + x_frac.clamp(0.0, 1.0) * w  # edge coordinate along the walk
        # the walk's edge coordinate 0 (R1's left edge) is the panorama centre; the ring wraps at T
        x = torch.remainder(ring_x + self.centre, t)
        return x / t


def _ring_walk(rig: CameraRig, missing: str, available: Sequence[str]) -> tuple[int, ...]:
    ring = rig.ring_order()
    avail = set(available)
    i = ring.index(missing)
    walk = [ring[(i + s) % len(ring)] for s in range(1, len(ring))]
    return tuple(rig.index(name) for name in walk if name in avail)


def panorama_layout(rig: CameraRig, missing: str, available: Sequence[str], width: int) -> PanoramaLayout:
    """The panorama layout for reconstructing camera ``missing`` from the ``available`` cameras.

    Args:
        rig: the N cameras (their ring layout).
        missing: name of the camera to reconstruct.
        available: names of the available cameras (order irrelevant); must not contain ``missing``.
        width: ``w``, columns of each camera's feature map.

    Returns:
        :class:`PanoramaLayout` with ``T = len(available) * w`` columns (module docstring for the layout).

    Example:
        >>> rig = CameraRig.nuscenes()
        >>> lay = panorama_layout(rig, "CAM_FRONT", [n for n in rig.names if n != "CAM_FRONT"], width=4)
        >>> [rig.names[c] for c in lay.camera[8:12:2].tolist()]  # just left and right of the centre
        ['CAM_FRONT_LEFT', 'CAM_FRONT_RIGHT']
    """
    check_rig_grid(rig, owner="panorama_layout")
    m = rig.index(missing)
    names = [rig.names[rig.index(a)] for a in available]
    if len(set(names)) != len(names):
        raise ValueError(f"panorama_layout: available cameras must be unique, got {list(available)}")
    if rig.names[m] in names:
        raise ValueError(f"panorama_layout: the missing camera {missing!r} is listed as available")
    if not names:
        raise ValueError(f"panorama_layout: no available camera to reconstruct {missing!r} from")
    if int(width) <= 0:
        raise ValueError(f"panorama_layout: width must be positive, got {width}")
    w = int(width)
    ring = _ring_walk(rig, rig.names[m], names)
    t = len(ring) * w
    walk_cam = torch.tensor(ring, dtype=torch.long).repeat_interleave(w)  # (T,) along the walk R1 .. L1
    walk_col = torch.arange(w, dtype=torch.long).repeat(len(ring))
    src = torch.remainder(torch.arange(t) - t // 2, t)  # panorama column p shows walk column p - T//2
    return PanoramaLayout(m, ring, w, walk_cam[src], walk_col[src])


def panorama_index(layouts: Sequence[PanoramaLayout]) -> torch.Tensor:
    """Stack the flat column indices of layouts of equal width: (J, T) long, for :func:`build_panorama`."""
    if not layouts:
        raise ValueError("panorama_index: need at least one layout")
    widths = {lay.total_width for lay in layouts}
    if len(widths) != 1:
        raise ValueError(f"panorama_index: layouts must share one panorama width, got {sorted(widths)}")
    return torch.stack([lay.flat_index() for lay in layouts])


def build_panorama(pv: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """Gather panoramas from per-camera feature maps (one gather, differentiable in ``pv``).

    Args:
        pv: (J, N, C, h, w) per-camera feature maps, one sample per panorama (repeat a sample's maps for
            several missing cameras).
        index: (J, T) long flat column indices ``camera * w + column`` (:meth:`PanoramaLayout.flat_index`).

    Returns:
        (J, C, h, T) panoramas.
    """
    if not isinstance(pv, torch.Tensor) or pv.ndim != 5:
        raise ValueError(
            f"build_panorama: pv must have shape (J, N, C, h, w), got {getattr(pv, 'shape', pv)}"
        )
    j, n, c, h, w = pv.shape
    if index.ndim != 2 or index.shape[0] != j:
        raise ValueError(f"build_panorama: index must have shape ({j}, T), got {tuple(index.shape)}")
    if index.numel() and (index.min() < 0 or index.max() >= n * w):
        raise ValueError(f"build_panorama: index out of range [0, {n * w}) for N={n} cameras of width {w}")
    flat = pv.permute(0, 2, 3, 1, 4).reshape(j, c, h, n * w)  # (J, C, h, N*w): camera-major columns
    idx = index.to(pv.device)[:, None, None, :].expand(j, c, h, index.shape[1])
    return torch.gather(flat, 3, idx)
