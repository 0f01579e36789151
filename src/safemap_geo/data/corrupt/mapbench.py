"""View masks and the 8 MapBench camera corruptions at 3 severities.

Images are ``(N, 3, H, W)`` (one sample) or ``(B, N, 3, H, W)`` float tensors in [0, 1]; dropped views are
black (0) and False in the returned ``view_mask``. Everything is deterministic given ``seed``: a sample's
random choices come from ``SeedSequence(seed, spawn_key=(corruption, severity, split, index))``.

MapBench's corruptions are those of its toolkit's generator code (RoboBEV's nuScenes-C generator: the
``imagecorruptions`` package at severities 2/4/5 for brightness, fog and motion blur, 1/2/3 for snow, and its
own low light, colour quantisation, camera crash and frame lost). Where MapBench's printed table and that code
disagree, ``protocol`` picks one (``docs/eval.md``):

================  ===============================================  ==========================================
corruption        ``mapbench_code`` (default) easy / moderate / hard  ``mapbench_table``
================  ===============================================  ==========================================
brightness        HSV value + 0.2 / 0.4 / 0.5                       same
low_light         scale 0.4 / 0.3 / 0.2, photons 120 / 50 / 30,      scale 0.5 / 0.4 / 0.3,
                  read noise 0.018 / 0.026 / 0.038                   photons 250 / 120 / 50,
                                                                     read noise 0.012 / 0.018 / 0.026
fog               (thickness, smoothness) (2.0, 2.0) / (2.5, 1.5) / (3.0, 1.4)   same
snow              (0.1,0.3,3,0.5,10,4,0.8) / (0.2,0.3,2,0.5,12,4,0.7) / (0.55,0.3,4,0.9,12,8,0.7)  same
motion_blur       (radius, sigma) (15, 5) / (15, 12) / (20, 15) native px, angle U[-45, 45] deg   same
color_quant       4 / 3 / 2 bits                                    5 / 4 / 3 bits
camera_crash      2 / 4 / 5 draws with replacement (1.83 / 3.11 /   exactly 2 / 4 / 5 distinct cameras
                  3.59 distinct on average), fixed for the split
frame_lost        each view dropped per frame with probability 2/6 / 4/6 / 5/6   same
================  ===============================================  ==========================================

Resolution: MapBench corrupts the camera's native image (1600 x 900 for nuScenes) and the model's loader then
resizes it bilinearly (``mmcv.imresize``: OpenCV ``INTER_LINEAR``, 2 x 2 taps, no anti-aliasing).
``native_size`` is that native ``(H, W)``; ``resolution`` says how a smaller image is corrupted:

- ``native``: brought to ``native_size`` (:func:`ops.native_view`: the view whose bilinear resize is the given
  one), corrupted with the reference's parameters, resized back bilinearly as the loader does. Faithful, slow
  (about a second per view and corruption on one CPU core);
- ``scaled`` (default): corrupted at its own size as the loader would see the native corruption. Snow's flakes
  and low light's noise are made at the native scale only at the 2 x 2 native taps of each pixel and mixed
  with the bilinear weights (the native image under the taps being the view's pixel); colour quantisation and
  brightness are pointwise, which under the taps of one pixel is exact; the motion blur trail is scaled and
  fog's map made at the native scale (smooth, so the resize keeps them); measured against the reference by
  the tests.

``native_size=None`` means the images are native: the reference's parameters apply as they are.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from safemap_geo.data.corrupt import ops
from safemap_geo.data.corrupt.measure import strength
from safemap_geo.data.corrupt.views import check_images, drop_views, random_view_mask
from safemap_geo.utils.conventions import SEVERITIES
from safemap_geo.utils.seeding import check_seed

__all__ = [
    "CORRUPTIONS",
    "SEVERITIES",
    "PROTOCOLS",
    "DEFAULT_PROTOCOL",
    "RESOLUTIONS",
    "PARAMETERS",
    "parameters",
    "check_protocol",
    "drop_views",
    "random_view_mask",
    "camera_crash_views",
    "frame_lost_mask",
    "corrupt",
    "check_corruption",
    "strength",
]

CORRUPTIONS: tuple[str, ...] = (
    "camera_crash",
    "frame_lost",
    "color_quant",
    "motion_blur",
    "brightness",
    "low_light",
    "fog",
    "snow",
)
PROTOCOLS: tuple[str, ...] = ("mapbench_code", "mapbench_table")
DEFAULT_PROTOCOL = "mapbench_code"
RESOLUTIONS: tuple[str, ...] = ("scaled", "native")

# The ``mapbench_code`` protocol (the default); ``_TABLE`` holds where ``mapbench_table`` differs.
PARAMETERS: dict[str, dict[str, object]] = {
    "brightness": {"easy": 0.2, "moderate": 0.4, "hard": 0.5},
    "low_light": {"easy": (0.4, 120.0, 0.018), "moderate": (0.3, 50.0, 0.026), "hard": (0.2, 30.0, 0.038)},
    "fog": {"easy": (2.0, 2.0), "moderate": (2.5, 1.5), "hard": (3.0, 1.4)},
    "snow": {
        "easy": (0.1, 0.3, 3, 0.5, 10, 4, 0.8),
        "moderate": (0.2, 0.3, 2, 0.5, 12, 4, 0.7),
        "hard": (0.55, 0.3, 4, 0.9, 12, 8, 0.7),
    },
    "motion_blur": {"easy": (15, 5), "moderate": (15, 12), "hard": (20, 15)},
    "color_quant": {"easy": 4, "moderate": 3, "hard": 2},
    "camera_crash": {"easy": 2, "moderate": 4, "hard": 5},
    "frame_lost": {"easy": 2 / 6, "moderate": 4 / 6, "hard": 5 / 6},
}
_TABLE: dict[str, dict[str, object]] = {
    "low_light": {"easy": (0.5, 250.0, 0.012), "moderate": (0.4, 120.0, 0.018), "hard": (0.3, 50.0, 0.026)},
    "color_quant": {"easy": 5, "moderate": 4, "hard": 3},
}


def check_protocol(protocol: str) -> str:
    """Validate a corruption protocol name; a :class:`ValueError` lists the valid ones."""
    if protocol not in PROTOCOLS:
        raise ValueError(f"unknown corruption protocol {protocol!r}; valid protocols are {list(PROTOCOLS)}")
    return protocol


def parameters(name: str, severity: str, protocol: str = DEFAULT_PROTOCOL) -> object:
    """The parameters of corruption ``name`` at ``severity`` under ``protocol`` (see the module table)."""
    check_corruption(name, severity)
    check_protocol(protocol)
    if protocol == "mapbench_table" and name in _TABLE:
        return _TABLE[name][severity]
    return PARAMETERS[name][severity]


_SPLIT_KEYS = {"train": 1, "val": 2, "test": 3}


def check_corruption(name: str, severity: str) -> tuple[str, str]:
    """Validate a corruption name and severity; a :class:`ValueError` lists the valid ones."""
    if name not in CORRUPTIONS:
        raise ValueError(f"unknown corruption {name!r}; valid corruptions are {list(CORRUPTIONS)}")
    if severity not in SEVERITIES:
        raise ValueError(f"unknown severity {severity!r}; valid severities are {list(SEVERITIES)}")
    return name, severity


def camera_crash_views(
    num_cameras: int, severity: str, seed: int = 0, protocol: str = DEFAULT_PROTOCOL
) -> tuple[int, ...]:
    """The cameras (sorted indices) that ``camera_crash`` drops for a whole split: fixed per (seed, severity).

    ``mapbench_code``: 2 / 4 / 5 uniform draws with replacement (the distinct ones drop); ``mapbench_table``:
    ``min(count, num_cameras)`` distinct cameras.
    """
    check_corruption("camera_crash", severity)
    check_protocol(protocol)
    if int(num_cameras) < 1:
        raise ValueError(f"num_cameras must be >= 1, got {num_cameras}")
    count = int(PARAMETERS["camera_crash"][severity])
    ss = np.random.SeedSequence(
        check_seed(seed), spawn_key=(CORRUPTIONS.index("camera_crash"), SEVERITIES.index(severity))
    )
    rng = np.random.default_rng(ss)
    if protocol == "mapbench_code":
        drawn = rng.choice(int(num_cameras), size=count, replace=True)
    else:
        drawn = rng.choice(int(num_cameras), size=min(count, int(num_cameras)), replace=False)
    return tuple(sorted({int(i) for i in drawn}))


def _sample_rng(seed: int, name: str, severity: str, split: str, index: int) -> np.random.Generator:
    if split not in _SPLIT_KEYS:
        raise ValueError(f"unknown split {split!r}; valid splits are {list(_SPLIT_KEYS)}")
    key = (
        CORRUPTIONS.index(name),
        SEVERITIES.index(severity),
        _SPLIT_KEYS[split],
        check_seed(index, "index"),
    )
    return np.random.default_rng(np.random.SeedSequence(check_seed(seed), spawn_key=key))


def frame_lost_mask(
    num_views: int, severity: str, seed: int = 0, index: int = 0, split: str = "test"
) -> torch.Tensor:
    """The ``frame_lost`` view mask (N,) of one sample: each view dropped with probability 2/6, 4/6 or 5/6."""
    check_corruption("frame_lost", severity)
    rng = _sample_rng(seed, "frame_lost", severity, split, index)
    return torch.as_tensor(rng.random(int(num_views)) >= float(PARAMETERS["frame_lost"][severity]))


def _per_view_numpy(images: torch.Tensor, fn) -> torch.Tensor:
    """Apply ``fn(view (H, W, 3) float32 numpy) -> same`` to every view of (N, 3, H, W)."""
    x = images.detach().to("cpu", torch.float32).clamp(0.0, 1.0).permute(0, 2, 3, 1).numpy()
    out = np.stack([fn(np.ascontiguousarray(x[i])) for i in range(x.shape[0])])
    return torch.from_numpy(out).permute(0, 3, 1, 2).to(device=images.device, dtype=images.dtype).contiguous()


def _at_native(fn, native_size: tuple[int, int]):
    """``fn`` applied on the view brought to ``native_size`` (:func:`ops.native_view`) and resized back as the
    loader does (:func:`ops.resize_bilinear`)."""

    def run(v: np.ndarray) -> np.ndarray:
        return ops.resize_bilinear(fn(ops.native_view(v, native_size)), v.shape[:2])

    return run


def _photometric(
    name: str,
    p: object,
    rng: np.random.Generator,
    size: tuple[int, int],
    native: tuple[int, int],
    resolution: str,
):
    """The per-view function of a photometric corruption for views of ``size`` from a ``native`` camera."""
    (h, w), (nh, nw) = size, native
    scaled = resolution == "scaled" and (h, w) != (nh, nw)
    if name == "low_light":
        s, cp, cg = p
        if scaled:
            return lambda v: ops.low_light_bilinear(v, s, cp, cg, rng, native)
        fn = lambda v: ops.low_light(v, s, cp, cg, rng)  # noqa: E731
    elif name == "fog":
        t, sm = p
        if scaled:
            return lambda v: ops.fog(v, t, sm, rng, native_size=native)
        fn = lambda v: ops.fog(v, t, sm, rng)  # noqa: E731
    elif name == "snow":
        if scaled:
            return lambda v: ops.snow(v, p, rng, native_size=native)
        fn = lambda v: ops.snow(v, p, rng)  # noqa: E731
    else:  # motion_blur
        r, sg = p
        if scaled:
            return lambda v: ops.motion_blur(v, r, sg, rng.uniform(-45.0, 45.0), scale=(h / nh, w / nw))
        fn = lambda v: ops.motion_blur(v, r, sg, rng.uniform(-45.0, 45.0))  # noqa: E731
    return fn if (h, w) == (nh, nw) else _at_native(fn, native)


def _corrupt_one(
    images: torch.Tensor,
    name: str,
    severity: str,
    seed: int,
    index: int,
    split: str,
    protocol: str,
    native: tuple[int, int],
    resolution: str,
) -> tuple[torch.Tensor, torch.Tensor]:
    n, _, h, w = images.shape
    mask = torch.ones(n, dtype=torch.bool)
    p = parameters(name, severity, protocol)
    rng = _sample_rng(seed, name, severity, split, index)
    if name == "camera_crash":
        mask[list(camera_crash_views(n, severity, seed, protocol))] = False
        out = drop_views(images, mask.to(images.device))
    elif name == "frame_lost":
        mask = frame_lost_mask(n, severity, seed, index, split)
        out = drop_views(images, mask.to(images.device))
    elif name == "brightness":  # pointwise: the same at every resolution
        out = ops.hsv_value_shift(images.clamp(0.0, 1.0), float(p))
    elif name == "color_quant":  # pointwise
        out = ops.posterize(images, int(p))
    else:
        out = _per_view_numpy(images, _photometric(name, p, rng, (h, w), native, resolution))
    return out, mask.to(images.device)


def _check_native(native_size: Sequence[int] | None, image_size: tuple[int, int]) -> tuple[int, int]:
    if native_size is None:
        return image_size
    try:
        nh, nw = (int(v) for v in native_size)
    except (TypeError, ValueError):
        raise ValueError(f"native_size must be (H, W) or None, got {native_size!r}") from None
    if nh < image_size[0] or nw < image_size[1]:
        raise ValueError(
            f"native_size {(nh, nw)} must be at least the image size {image_size}: corruptions "
            "are applied at the camera's native resolution or scaled down from it"
        )
    return nh, nw


def corrupt(
    images: torch.Tensor,
    name: str,
    severity: str,
    seed: int = 0,
    index: int | Sequence[int] = 0,
    split: str = "test",
    *,
    protocol: str = DEFAULT_PROTOCOL,
    native_size: Sequence[int] | None = None,
    resolution: str = "scaled",
) -> tuple[torch.Tensor, torch.Tensor]:
    """Apply one MapBench corruption to one sample (or a batch).

    Args:
        images: (N, 3, H, W) or (B, N, 3, H, W) float in [0, 1].
        name: one of :data:`CORRUPTIONS`.
        severity: one of :data:`SEVERITIES`.
        seed: corruption seed (>= 0). ``camera_crash`` depends on it alone (the same cameras for the split).
        index: the sample's index in its split; for a batch an int (sample b gets ``index + b``) or B ints.
        split: ``train``, ``val`` or ``test``.
        protocol: one of :data:`PROTOCOLS` (see the module docstring).
        native_size: the cameras' native ``(H, W)`` the images were resized from (None: they are native).
        resolution: ``scaled`` or ``native`` (see the module docstring); no effect when the images are native.

    Returns:
        ``(images, view_mask)``: corrupted images, same shape, dtype and device (a new tensor), and the bool
        view mask (N,) or (B, N), False for dropped (black) views.
    """
    check_corruption(name, severity)
    check_protocol(protocol)
    check_images(images)
    check_seed(seed)
    if resolution not in RESOLUTIONS:
        raise ValueError(
            f"unknown corruption resolution {resolution!r}; valid resolutions are {list(RESOLUTIONS)}"
        )
    native = _check_native(native_size, tuple(images.shape[-2:]))
    args = (protocol, native, resolution)
    if images.ndim == 4:
        if not isinstance(index, int | np.integer):
            raise ValueError(f"index must be an int for one sample, got {index!r}")
        return _corrupt_one(images, name, severity, seed, check_seed(index, "index"), split, *args)
    b = images.shape[0]
    indices = (
        [int(index) + i for i in range(b)] if isinstance(index, int | np.integer) else [int(i) for i in index]
    )
    if len(indices) != b:
        raise ValueError(f"index must give {b} indices for a batch of {b}, got {len(indices)}")
    outs, masks = zip(
        *(_corrupt_one(images[i], name, severity, seed, indices[i], split, *args) for i in range(b))
    )
    return torch.stack(outs), torch.stack(masks)
