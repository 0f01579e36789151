"""Reference-point samplers of G-PVR: where on the panorama the missing view's queries start looking.

Every sampler returns, for one :class:`~safemap_geo.models.panorama.PanoramaLayout`, reference points of
shape ``(Q, K, 2)``: ``K`` points for each of the ``Q = h * w`` queries of the missing view's query map, in
normalised panorama coordinates ``(x, y) in [0, 1]^2`` (x along the width ``T = N_a * w``, y along the
height ``h``; edge coordinates divided by the size, so ``grid_sample`` takes ``2 p - 1`` with
``align_corners=False``).

The random draws are made once, at construction, with a seeded :class:`torch.Generator`, and kept as
(persistent) buffers: inference is deterministic, costs a few element-wise operations per call, and a
checkpoint restores the same points. :meth:`ReferenceSampler.resample` redraws them (a training option).
Every change of the draws (a redraw, a checkpoint load, :meth:`ReferenceSampler.draws_changed`) advances the
sampler's ``generation``, so what its users derive from the draws can tell when to recompute.

- ``image`` (the paper's Gaussian-PVR): ``p_x ~ N(T / 2, sigma^2)`` with ``sigma`` in feature columns
  (default 3), centred on the seam between the missing camera's two neighbours (the panorama centre, see
  :mod:`~safemap_geo.models.panorama`); ``p_y ~ U(0, h)``.
- ``ray``: directions around the missing camera in 3D, azimuth ``~ N(az_m, sigma_deg^2)``, elevation
  ``~ U(the camera's vertical field of view)``, each sent through the rig geometry
  (:func:`~safemap_geo.geometry.directions_to_pixels`) to the available camera and pixel that see it, or
  the nearest available image (pixel clamped to its border) when none does, then placed on the panorama by
  the layout's column map. See :class:`RaySampler` for the default ``sigma_deg``.
- ``uniform`` (the paper's Standard-PVR): ``(p_x, p_y) ~ U([0, 1]^2)``.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from safemap_geo.geometry.checks import check_rig_grid
from safemap_geo.geometry.rays import angles_to_directions, directions_to_pixels, ray_angles
from safemap_geo.geometry.rig import CameraRig
from safemap_geo.models.calibration import LRUCache, rig_fingerprint
from safemap_geo.models.panorama import PanoramaLayout

__all__ = ["ReferenceSampler", "ImageSampler", "UniformSampler", "RaySampler", "build_sampler", "SAMPLERS"]

SAMPLERS = ("mean", "uniform", "image", "ray")


def _check_counts(num_queries: int, num_points: int) -> tuple[int, int]:
    q, k = int(num_queries), int(num_points)
    if q <= 0 or k <= 0:
        raise ValueError(
            f"sampler: num_queries and num_points must be positive, got {num_queries}, {num_points}"
        )
    return q, k


def _draws_loaded(module: ReferenceSampler, incompatible_keys) -> None:
    """``load_state_dict`` post hook: the draws were restored in place."""
    module.draws_changed()


class ReferenceSampler(nn.Module):
    """Base class: seeded draws kept as buffers, ``forward(layout, height) -> (Q, K, 2)``.

    Args:
        num_queries: ``Q`` (``h * w`` of the missing view's query map).
        num_points: ``K`` reference points per query.
        seed: seed of the generator of the draws.

    Attributes:
        generation: int, advanced by every change of the draws (:meth:`resample`, ``load_state_dict``,
            :meth:`draws_changed`): results derived from the draws are valid while it stays the same.
    """

    def __init__(self, num_queries: int, num_points: int, seed: int = 0) -> None:
        super().__init__()
        self.num_queries, self.num_points = _check_counts(num_queries, num_points)
        self.seed = int(seed)
        self._generator = torch.Generator().manual_seed(self.seed)
        self.generation = 0
        self.register_load_state_dict_post_hook(_draws_loaded)

    def draws_changed(self) -> None:
        """Record that the draws changed (call it after editing them in place by hand): advances
        ``generation`` and forgets what the sampler cached from them."""
        self.generation += 1

    def _draw(self) -> dict[str, torch.Tensor]:  # pragma: no cover - abstract
        raise NotImplementedError

    def _register_draws(self) -> None:
        for name, value in self._draw().items():
            self.register_buffer(name, value)

    @torch.no_grad()
    def resample(self) -> None:
        """Redraw the random draws in place from the sampler's generator (continues its stream)."""
        for name, value in self._draw().items():
            getattr(self, name).copy_(value)
        self.draws_changed()

    def forward(
        self, layout: PanoramaLayout, height: int, rig: CameraRig | None = None
    ) -> torch.Tensor:  # pragma: no cover - abstract
        """Reference points (Q, K, 2); ``rig``: the sample's calibration (None: the construction rig)."""
        raise NotImplementedError


class ImageSampler(ReferenceSampler):
    """The paper's Gaussian sampler in panorama pixels: ``p_x ~ N(T/2, sigma^2)``, ``p_y ~ U(0, h)``.

    Args:
        num_queries, num_points, seed: see :class:`ReferenceSampler`.
        sigma: standard deviation of ``p_x`` in feature columns (the paper's 3; stable over 1..5).

    ``p_x`` is centred on :attr:`PanoramaLayout.centre` (``T // 2``, i.e. ``N_a * w / 2`` for an even number
    of columns) and clamped to the panorama.
    """

    def __init__(self, num_queries: int, num_points: int, sigma: float = 3.0, seed: int = 0) -> None:
        super().__init__(num_queries, num_points, seed)
        if not (math.isfinite(float(sigma)) and float(sigma) > 0):
            raise ValueError(f"ImageSampler: sigma must be positive and finite, got {sigma}")
        self.sigma = float(sigma)
        self._register_draws()

    def _draw(self) -> dict[str, torch.Tensor]:
        shape = (self.num_queries, self.num_points)
        return {
            "z": torch.randn(shape, generator=self._generator),
            "u": torch.rand(shape, generator=self._generator),
        }

    def forward(self, layout: PanoramaLayout, height: int, rig: CameraRig | None = None) -> torch.Tensor:
        """Reference points (Q, K, 2) normalised to the panorama of ``layout`` (in pixels: no calibration)."""
        t = layout.total_width
        x = ((layout.centre + self.sigma * self.z) / t).clamp(0.0, 1.0)
        return torch.stack([x, self.u], dim=-1)


class UniformSampler(ReferenceSampler):
    """Reference points uniform over the whole panorama (the paper's Standard-PVR baseline)."""

    def __init__(self, num_queries: int, num_points: int, seed: int = 0) -> None:
        super().__init__(num_queries, num_points, seed)
        self._register_draws()

    def _draw(self) -> dict[str, torch.Tensor]:
        return {"uv": torch.rand((self.num_queries, self.num_points, 2), generator=self._generator)}

    def forward(self, layout: PanoramaLayout, height: int, rig: CameraRig | None = None) -> torch.Tensor:
        """Reference points (Q, K, 2), the same for every layout and calibration."""
        return self.uv


def vertical_fov_range(rig: CameraRig) -> torch.Tensor:
    """Elevation range (N, 2) in degrees ``(lowest, highest)`` of each camera along its principal column.

    The rays through the top and bottom image edges at ``u = c_x`` (pixel-centre convention: ``v = -0.5`` and
    ``v = H - 0.5``), so pitch and principal-point offsets are taken into account.
    """
    h, _ = rig.image_size
    K = rig.intrinsics.double()
    cx = K[:, 0, 2]
    top = torch.stack([cx, torch.full_like(cx, -0.5), torch.ones_like(cx)], dim=-1)
    bottom = torch.stack([cx, torch.full_like(cx, h - 0.5), torch.ones_like(cx)], dim=-1)
    pix = torch.stack([top, bottom], dim=1)  # (N, 2, 3)
    d_cam = torch.einsum("nij,nkj->nki", torch.linalg.inv(K), pix)
    d_ego = torch.einsum("nij,nkj->nki", rig.ego_T_cam[:, :3, :3].double(), d_cam)
    _, el = ray_angles(d_ego)
    return torch.sort(el, dim=1).values


class RaySampler(ReferenceSampler):
    """Gaussian sampler in 3D: directions around the missing camera, sent through the rig geometry.

    For missing camera ``m``: azimuth ``~ N(az_m, sigma_m^2)`` (``az_m`` its optical-axis azimuth),
    elevation ``~ U(el_lo_m, el_hi_m)`` (its vertical field of view, :func:`vertical_fov_range`); each
    direction goes to the available camera that sees it and its pixel (or to the nearest available image,
    pixel clamped to the border); the pixel's horizontal fraction ``(u + 0.5) / W`` becomes a panorama x via
    the layout's column map and ``(v + 0.5) / H`` the panorama y. So the points follow the real angular
    layout of the rig, not panorama pixel distance.

    Choice of ``sigma_deg`` (default ``None`` = half the missing camera's horizontal field of view): the
    literal analogue of the image sampler, ``sigma`` columns times the neighbours' degrees per feature
    column (3 x ~3 deg = ~9 deg on nuScenes at 22 feature columns), would put almost every direction inside
    the blind sector between the neighbours (on nuScenes CAM_FRONT's neighbours begin 23 deg either side of
    its axis), where all of them collapse onto the two clamped inner-edge columns. With ``hfov_m / 2`` the
    draws cover the field of view the reconstruction must fill (68% within it); the share of the missing
    field that a neighbour does see lands at its true place inside that neighbour's image, the unseen share
    piles up at the neighbours' inner edges (as the image sampler's mass does at the seam) and the tail
    reaches the neighbours' far sides. ``sigma_deg`` sets one value for every camera.

    Args:
        rig: the rig (``image_size`` = the images the feature maps cover).
        num_queries, num_points, seed: see :class:`ReferenceSampler`.
        sigma_deg: azimuth standard deviation in degrees; ``None`` -> half of each camera's hfov.
    """

    def __init__(
        self,
        rig: CameraRig,
        num_queries: int,
        num_points: int,
        sigma_deg: float | None = None,
        seed: int = 0,
    ) -> None:
        super().__init__(num_queries, num_points, seed)
        check_rig_grid(rig, owner="RaySampler")
        self.rig = rig.to(dtype=torch.float64)
        if sigma_deg is not None and not (math.isfinite(float(sigma_deg)) and float(sigma_deg) > 0):
            raise ValueError(f"RaySampler: sigma_deg must be positive and finite, got {sigma_deg}")
        self.sigma_deg = None if sigma_deg is None else float(sigma_deg)
        axis, sigma, elevation = self._angles(self.rig)
        self.register_buffer("axis_azimuth", axis, persistent=False)
        self.register_buffer("azimuth_sigma", sigma, persistent=False)
        self.register_buffer("elevation_range", elevation, persistent=False)
        self._register_draws()
        self._cache = LRUCache(512)  # (calibration, layout) -> reference points

    def _angles(self, rig: CameraRig) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(axis azimuth (N,), azimuth sigma (N,), elevation range (N, 2))`` in degrees of a rig
        (float32)."""
        rig = rig.to(dtype=torch.float64)
        if self.sigma_deg is None:
            sigma = rig.fields_of_view()[:, 0] / 2
        else:
            sigma = torch.full((len(rig),), self.sigma_deg, dtype=torch.float64)
        return rig.azimuths().float(), sigma.float(), vertical_fov_range(rig).float()

    def _draw(self) -> dict[str, torch.Tensor]:
        shape = (len(self.rig), self.num_queries, self.num_points)
        return {
            "z": torch.randn(shape, generator=self._generator),
            "u": torch.rand(shape, generator=self._generator),
        }

    def draws_changed(self) -> None:
        super().draws_changed()
        self._cache.clear()  # the points of the old draws

    def directions(self, missing: int, rig: CameraRig | None = None) -> torch.Tensor:
        """The sampled unit directions (Q, K, 3) in the ego frame for missing camera index ``missing``, around
        its axis in ``rig``'s calibration (default: the construction rig's)."""
        if rig is None:
            axis, sigma, elevation = self.axis_azimuth, self.azimuth_sigma, self.elevation_range
        else:
            axis, sigma, elevation = (t.to(self.z.device) for t in self._angles(rig))
        az = axis[missing] + sigma[missing] * self.z[missing]
        lo, hi = elevation[missing]
        el = lo + (hi - lo) * self.u[missing]
        return angles_to_directions(az.double(), el.double())

    def forward(self, layout: PanoramaLayout, height: int, rig: CameraRig | None = None) -> torch.Tensor:
        """Reference points (Q, K, 2) for ``layout`` in ``rig``'s calibration (default: the construction rig),
        computed once per (calibration, layout), then cached (bounded LRU)."""
        fp = None if rig is None else rig_fingerprint(rig)
        key = (fp, layout.missing, layout.ring, layout.width, self.z.device, self.z.dtype)
        return self._cache.get(key, lambda: self._points(layout, rig))

    def _points(self, layout: PanoramaLayout, rig: CameraRig | None) -> torch.Tensor:
        geometry = self.rig if rig is None else rig.to(dtype=torch.float64)
        if len(geometry) != len(self.rig):
            raise ValueError(
                f"RaySampler: calibration has {len(geometry)} cameras, the sampler {len(self.rig)}"
            )
        if not 0 <= layout.missing < len(self.rig) or any(not 0 <= c < len(self.rig) for c in layout.ring):
            raise ValueError(
                f"RaySampler: layout cameras {layout.ring} do not belong to a rig of {len(self.rig)} cameras"
            )
        q, k = self.num_queries, self.num_points
        dirs = self.directions(layout.missing, rig).reshape(q * k, 3).cpu()
        hit = directions_to_pixels(dirs, geometry, cameras=list(layout.ring))
        h_img, w_img = geometry.image_size
        x_frac = (hit.uv[:, 0] + 0.5) / w_img
        y = ((hit.uv[:, 1] + 0.5) / h_img).clamp(0.0, 1.0)
        x = layout.to_panorama_x(hit.camera, x_frac)
        return torch.stack([x, y], dim=-1).reshape(q, k, 2).to(device=self.z.device, dtype=self.z.dtype)


def build_sampler(
    name: str,
    rig: CameraRig,
    num_queries: int,
    num_points: int,
    sigma: float = 3.0,
    sigma_deg: float | None = None,
    seed: int = 0,
) -> ReferenceSampler | None:
    """The sampler called ``name`` (one of :data:`SAMPLERS`); ``None`` for ``mean`` (no attention)."""
    if name == "mean":
        return None
    if name == "image":
        return ImageSampler(num_queries, num_points, sigma=sigma, seed=seed)
    if name == "uniform":
        return UniformSampler(num_queries, num_points, seed=seed)
    if name == "ray":
        return RaySampler(rig, num_queries, num_points, sigma_deg=sigma_deg, seed=seed)
    raise ValueError(f"unknown G-PVR sampler {name!r}; choose one of {list(SAMPLERS)}")
