"""Multi-camera rigs: intrinsics, extrinsics and the ring layout of the cameras.

Conventions (used throughout :mod:`safemap_geo.geometry`):

- ego frame: x forward, y left, z up, metres, origin on the ground below the rear axle (nuScenes);
- camera frame: OpenCV, x right, y down, z forward (optical axis);
- ``ego_T_cam`` (4, 4) maps homogeneous camera-frame points into the ego frame: ``p_ego = ego_T_cam @ p_cam``;
- pixels: ``(u, v)`` with ``u`` the column and ``v`` the row, the centre of the top-left pixel at ``(0, 0)``
  (OpenCV's convention), so an image of width ``W`` spans ``u`` in ``[-0.5, W - 0.5]``;
- azimuth: angle of a direction in the ego ground plane, counter-clockwise from +x (so +90 deg is the left),
  in degrees in ``(-180, 180]``.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch
from kornia.geometry.conversions import quaternion_to_rotation_matrix

__all__ = ["RIG_PRESETS", "CameraRig", "scale_intrinsics"]

#: the preset rigs, by name: :meth:`CameraRig.preset` builds one
RIG_PRESETS: tuple[str, ...] = ("nuscenes", "argoverse2")

# nuScenes calibrated_sensor records of one vehicle (scene-0061, v1.0-mini): rotation quaternion (w, x, y, z)
# and translation (m) camera -> ego, camera matrix for 1600 x 900 images.
_NUSCENES_CALIBRATION: dict[str, dict[str, Sequence[float]]] = {
    "CAM_FRONT": {
        "q": (0.4998015430569128, -0.5030316162024876, 0.4997798114386805, -0.49737083824542755),
        "t": (1.70079118954, 0.0159456324149, 1.51095763913),
        "f": (1266.417203046554, 1266.417203046554),
        "c": (816.2670197447984, 491.50706579294757),
    },
    "CAM_FRONT_RIGHT": {
        "q": (0.2060347966337182, -0.2026940577919598, 0.6824507824531167, -0.6713610884174485),
        "t": (1.5508477543, -0.493404796419, 1.49574800619),
        "f": (1260.8474446004698, 1260.8474446004698),
        "c": (807.968244525554, 495.3344268742088),
    },
    "CAM_FRONT_LEFT": {
        "q": (0.6757265034669446, -0.6736266522251881, 0.21214015046209478, -0.21122827103904068),
        "t": (1.52387798135, 0.494631336551, 1.50932822144),
        "f": (1272.5979470598488, 1272.5979470598488),
        "c": (826.6154927353808, 479.75165386361925),
    },
    "CAM_BACK": {
        "q": (0.5037872666382278, -0.49740249788611096, -0.4941850223835201, 0.5045496097725578),
        "t": (0.0283260309358, 0.00345136761476, 1.57910346144),
        "f": (809.2209905677063, 809.2209905677063),
        "c": (829.2196003259838, 481.77842384512485),
    },
    "CAM_BACK_LEFT": {
        "q": (0.6924185592174665, -0.7031619420114925, -0.11648342771943819, 0.11203317912370753),
        "t": (1.03569100218, 0.484795032713, 1.59097014818),
        "f": (1256.7414812095406, 1256.7414812095406),
        "c": (792.1125740759628, 492.7757465151356),
    },
    "CAM_BACK_RIGHT": {
        "q": (0.12280980120078765, -0.132400842670559, -0.7004305821080721, 0.690496031265798),
        "t": (1.0148780988, -0.480568219723, 1.56239545128),
        "f": (1259.5137405846733, 1259.5137405846733),
        "c": (807.2529053838625, 501.19579884916527),
    },
}

# Argoverse 2 ring cameras, an approximate layout of the published sensor suite: name -> (yaw deg,
# translation m, focal px). The front centre camera is portrait 1550 x 2048 (W x H), the other six
# 2048 x 1550. All images of a rig share one size here, so the front centre is given at the landscape size
# with its focal length kept; use `CameraRig(...)` directly for per-camera sizes of a real log.
_ARGOVERSE2_LAYOUT: dict[str, tuple[float, tuple[float, float, float], float]] = {
    "ring_front_center": (0.0, (1.63, 0.00, 1.40), 1773.0),
    "ring_front_left": (45.0, (1.55, 0.26, 1.40), 1686.0),
    "ring_front_right": (-45.0, (1.55, -0.26, 1.40), 1686.0),
    "ring_side_left": (99.0, (1.28, 0.48, 1.40), 1686.0),
    "ring_side_right": (-99.0, (1.28, -0.48, 1.40), 1686.0),
    "ring_rear_left": (153.0, (-0.12, 0.43, 1.40), 1686.0),
    "ring_rear_right": (-153.0, (-0.12, -0.43, 1.40), 1686.0),
}


def _camera_rotation_from_yaw(yaw_deg: float, pitch_deg: float = 0.0) -> torch.Tensor:
    """Rotation (3, 3) whose columns are the camera's x (right), y (down), z (forward) axes in the ego frame.

    Args:
        yaw_deg: azimuth of the optical axis, counter-clockwise from ego +x.
        pitch_deg: tilt of the optical axis, positive looking down.
    """
    yaw, pitch = math.radians(yaw_deg), math.radians(pitch_deg)
    forward = torch.tensor(
        [math.cos(yaw) * math.cos(pitch), math.sin(yaw) * math.cos(pitch), -math.sin(pitch)],
        dtype=torch.float64,
    )
    right = torch.tensor([math.sin(yaw), -math.cos(yaw), 0.0], dtype=torch.float64)
    down = torch.linalg.cross(forward, right)
    return torch.stack([right, down, forward], dim=-1)


def _rigid(rotation: torch.Tensor, translation: torch.Tensor) -> torch.Tensor:
    """Stack a rotation (3, 3) and a translation (3,) into a homogeneous transform (4, 4)."""
    out = torch.eye(4, dtype=rotation.dtype)
    out[:3, :3] = rotation
    out[:3, 3] = translation
    return out


def scale_intrinsics(K: torch.Tensor, sx: float | torch.Tensor, sy: float | torch.Tensor) -> torch.Tensor:
    """Camera matrices (..., 3, 3) for images scaled by ``(sx, sy)`` (numbers or tensors of K's batch shape),
    OpenCV pixel centres kept.

    A pixel centre ``u`` of the original image lands at ``(u + 0.5) * s - 0.5``, so the focal lengths and the
    skew scale by ``s`` and the principal point becomes ``(c + 0.5) * s - 0.5``. Returns a new tensor.
    """
    K = K.clone()
    K[..., 0, 0] = K[..., 0, 0] * sx
    K[..., 0, 1] = K[..., 0, 1] * sx
    K[..., 0, 2] = (K[..., 0, 2] + 0.5) * sx - 0.5
    K[..., 1, 1] = K[..., 1, 1] * sy
    K[..., 1, 2] = (K[..., 1, 2] + 0.5) * sy - 0.5
    return K


def _pinhole(fx: float, fy: float, cx: float, cy: float) -> torch.Tensor:
    """Camera matrix (3, 3)."""
    return torch.tensor([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]], dtype=torch.float64)


@dataclass(frozen=True, eq=False)
class CameraRig:
    """A rig of ``N`` pinhole cameras that share one image size.

    Attributes:
        names: camera names, ``N`` unique strings, in the order of every per-camera tensor.
        intrinsics: camera matrices ``K`` (N, 3, 3) for images of ``image_size``.
        ego_T_cam: camera-to-ego rigid transforms (N, 4, 4).
        image_size: ``(H, W)`` in pixels.

    Construction validates everything and raises a :class:`ValueError` naming the camera and the problem.
    Tensors are stored as given (float32 or float64); use :meth:`to` to change dtype or device.
    """

    names: tuple[str, ...]
    intrinsics: torch.Tensor
    ego_T_cam: torch.Tensor
    image_size: tuple[int, int]

    def __post_init__(self) -> None:
        names = tuple(self.names)
        object.__setattr__(self, "names", names)
        if len(names) == 0:
            raise ValueError("CameraRig: a rig needs at least one camera (names is empty)")
        if any(not isinstance(n, str) or not n for n in names):
            raise ValueError(f"CameraRig: camera names must be non-empty strings, got {names!r}")
        if len(set(names)) != len(names):
            raise ValueError(f"CameraRig: camera names must be unique, got {names!r}")
        n = len(names)
        K = torch.as_tensor(self.intrinsics)
        T = torch.as_tensor(self.ego_T_cam)
        if not K.is_floating_point():
            K = K.double()
        if not T.is_floating_point():
            T = T.double()
        if K.shape != (n, 3, 3):
            raise ValueError(
                f"CameraRig: intrinsics must have shape ({n}, 3, 3) for {n} cameras, got {tuple(K.shape)}"
            )
        if T.shape != (n, 4, 4):
            raise ValueError(
                f"CameraRig: ego_T_cam must have shape ({n}, 4, 4) for {n} cameras, got {tuple(T.shape)}"
            )
        try:
            h, w = (int(s) for s in self.image_size)
        except (TypeError, ValueError):
            raise ValueError(f"CameraRig: image_size must be (H, W), got {self.image_size!r}") from None
        if h <= 0 or w <= 0:
            raise ValueError(f"CameraRig: image_size must be positive, got (H, W) = ({h}, {w})")
        object.__setattr__(self, "image_size", (h, w))
        for i, name in enumerate(names):
            k, t = K[i].detach().double(), T[i].detach().double()
            if not torch.isfinite(k).all():
                raise ValueError(f"CameraRig: camera {name!r}: intrinsics contain NaN or inf")
            if not torch.isfinite(t).all():
                raise ValueError(f"CameraRig: camera {name!r}: ego_T_cam contains NaN or inf")
            if k[0, 0] <= 0 or k[1, 1] <= 0:
                raise ValueError(
                    f"CameraRig: camera {name!r}: focal lengths must be positive, got fx={k[0, 0]:.4g}, "
                    f"fy={k[1, 1]:.4g}"
                )
            if (
                not torch.allclose(k[2], k.new_tensor([0.0, 0.0, 1.0]), atol=1e-6)
                or abs(float(k[1, 0])) > 1e-6
            ):
                raise ValueError(
                    f"CameraRig: camera {name!r}: intrinsics must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]]"
                )
            if not torch.allclose(t[3], t.new_tensor([0.0, 0.0, 0.0, 1.0]), atol=1e-6):
                raise ValueError(f"CameraRig: camera {name!r}: ego_T_cam last row must be [0, 0, 0, 1]")
            r = t[:3, :3]
            if not torch.allclose(r.T @ r, torch.eye(3, dtype=r.dtype), atol=1e-4):
                raise ValueError(
                    f"CameraRig: camera {name!r}: ego_T_cam rotation is not orthonormal (not rigid)"
                )
            if torch.linalg.det(r) < 0:
                raise ValueError(
                    f"CameraRig: camera {name!r}: ego_T_cam rotation has det -1 (a reflection, not rigid)"
                )
        object.__setattr__(self, "intrinsics", K)
        object.__setattr__(self, "ego_T_cam", T)

    # ------------------------------------------------------------------ presets
    @classmethod
    def nuscenes(cls, image_size: tuple[int, int] | None = None) -> CameraRig:
        """The 6 cameras of a nuScenes vehicle (published calibration), 1600 x 900 unless ``image_size``.

        Camera order is MapTR's: CAM_FRONT, CAM_FRONT_RIGHT, CAM_FRONT_LEFT, CAM_BACK, CAM_BACK_LEFT,
        CAM_BACK_RIGHT.
        """
        names, Ks, Ts = [], [], []
        for name, c in _NUSCENES_CALIBRATION.items():
            q = torch.tensor(c["q"], dtype=torch.float64)
            rotation = quaternion_to_rotation_matrix(q / q.norm())
            names.append(name)
            Ks.append(_pinhole(*c["f"], *c["c"]))
            Ts.append(_rigid(rotation, torch.tensor(c["t"], dtype=torch.float64)))
        rig = cls(tuple(names), torch.stack(Ks), torch.stack(Ts), (900, 1600))
        return rig.resized(*image_size) if image_size is not None else rig

    @classmethod
    def argoverse2(cls, image_size: tuple[int, int] | None = None) -> CameraRig:
        """The 7 Argoverse 2 ring cameras (approximate published layout), 1550 x 2048 (H x W) unless
        ``image_size``."""
        h, w = 1550, 2048
        names, Ks, Ts = [], [], []
        for name, (yaw, t, f) in _ARGOVERSE2_LAYOUT.items():
            names.append(name)
            Ks.append(_pinhole(f, f, (w - 1) / 2, (h - 1) / 2))
            Ts.append(_rigid(_camera_rotation_from_yaw(yaw), torch.tensor(t, dtype=torch.float64)))
        rig = cls(tuple(names), torch.stack(Ks), torch.stack(Ts), (h, w))
        return rig.resized(*image_size) if image_size is not None else rig

    @classmethod
    def preset(cls, name: str, image_size: tuple[int, int] | None = None) -> CameraRig:
        """The preset rig ``name`` (one of :data:`RIG_PRESETS`, else ValueError) at ``image_size`` (H, W)."""
        if name not in RIG_PRESETS:
            raise ValueError(f"unknown rig preset {name!r}; valid presets are {list(RIG_PRESETS)}")
        return getattr(cls, name)(image_size)

    @classmethod
    def from_yaws(
        cls,
        names: Sequence[str],
        yaws_deg: Sequence[float],
        image_size: tuple[int, int],
        hfov_deg: float | Sequence[float] = 70.0,
        height: float = 1.5,
        pitch_deg: float = 0.0,
        translations: Sequence[Sequence[float]] | None = None,
    ) -> CameraRig:
        """A synthetic rig of level cameras at given azimuths (handy for tests and new layouts).

        Args:
            names: N camera names.
            yaws_deg: N optical-axis azimuths (deg, counter-clockwise from ego +x).
            image_size: (H, W).
            hfov_deg: horizontal field of view, one for all or N values.
            height: mounting height (m) when ``translations`` is None (cameras then sit at the ego origin).
            pitch_deg: downward tilt of every camera.
            translations: N camera centres in the ego frame (m).
        """
        h, w = image_size
        n = len(names)
        fovs = [float(hfov_deg)] * n if isinstance(hfov_deg, int | float) else [float(f) for f in hfov_deg]
        if len(yaws_deg) != n or len(fovs) != n:
            raise ValueError(
                f"CameraRig.from_yaws: need {n} yaws and fields of view, got {len(yaws_deg)} and {len(fovs)}"
            )
        Ks, Ts = [], []
        for i in range(n):
            f = (w / 2) / math.tan(math.radians(fovs[i]) / 2)
            t = translations[i] if translations is not None else (0.0, 0.0, height)
            Ks.append(_pinhole(f, f, (w - 1) / 2, (h - 1) / 2))
            Ts.append(
                _rigid(
                    _camera_rotation_from_yaw(yaws_deg[i], pitch_deg), torch.tensor(t, dtype=torch.float64)
                )
            )
        return cls(tuple(names), torch.stack(Ks), torch.stack(Ts), (h, w))

    # ------------------------------------------------------------------ derived rigs
    def resized(self, height: int, width: int) -> CameraRig:
        """The same rig for images resized to ``(height, width)``: intrinsics scaled, pixel centres kept.

        With OpenCV's pixel-centre convention the scaled principal point is ``(c + 0.5) * s - 0.5``.
        """
        if int(height) <= 0 or int(width) <= 0:
            raise ValueError(f"CameraRig.resized: size must be positive, got ({height}, {width})")
        h0, w0 = self.image_size
        K = scale_intrinsics(self.intrinsics, width / w0, height / h0)
        return CameraRig(self.names, K, self.ego_T_cam.clone(), (int(height), int(width)))

    def subset(self, names: Sequence[str]) -> CameraRig:
        """The rig restricted to ``names`` (in that order)."""
        idx = [self.index(n) for n in names]
        return CameraRig(tuple(names), self.intrinsics[idx], self.ego_T_cam[idx], self.image_size)

    def to(self, device: torch.device | str | None = None, dtype: torch.dtype | None = None) -> CameraRig:
        """The rig with its tensors moved to ``device`` and/or cast to ``dtype``."""
        return CameraRig(
            self.names,
            self.intrinsics.to(device=device, dtype=dtype),
            self.ego_T_cam.to(device=device, dtype=dtype),
            self.image_size,
        )

    # ------------------------------------------------------------------ queries
    def __len__(self) -> int:
        return len(self.names)

    def __repr__(self) -> str:
        h, w = self.image_size
        return f"CameraRig({len(self)} cameras {list(self.names)}, image {h}x{w})"

    def index(self, name: str) -> int:
        """Index of camera ``name``; a :class:`ValueError` listing the known cameras otherwise."""
        try:
            return self.names.index(name)
        except ValueError:
            raise ValueError(f"unknown camera {name!r}; this rig has {list(self.names)}") from None

    @property
    def cam_T_ego(self) -> torch.Tensor:
        """Ego-to-camera transforms (N, 4, 4), the inverses of ``ego_T_cam``."""
        r = self.ego_T_cam[:, :3, :3]
        t = self.ego_T_cam[:, :3, 3:]
        out = torch.zeros_like(self.ego_T_cam)
        out[:, :3, :3] = r.transpose(-1, -2)
        out[:, :3, 3:] = -r.transpose(-1, -2) @ t
        out[:, 3, 3] = 1.0
        return out

    @property
    def centres(self) -> torch.Tensor:
        """Camera centres in the ego frame (N, 3), metres."""
        return self.ego_T_cam[:, :3, 3]

    def azimuths(self) -> torch.Tensor:
        """Optical-axis azimuths (N,) in degrees, in (-180, 180], counter-clockwise from ego +x."""
        z = self.ego_T_cam[:, :3, 2]
        az = torch.rad2deg(torch.atan2(z[:, 1], z[:, 0]))
        return torch.where(az <= -180.0, az + 360.0, az)

    def fields_of_view(self) -> torch.Tensor:
        """Horizontal and vertical fields of view (N, 2) in degrees (pinhole, principal point offsets
        included)."""
        h, w = self.image_size
        K = self.intrinsics
        fx, fy, cx, cy = K[:, 0, 0], K[:, 1, 1], K[:, 0, 2], K[:, 1, 2]
        hfov = torch.atan((cx + 0.5) / fx) + torch.atan((w - 0.5 - cx) / fx)
        vfov = torch.atan((cy + 0.5) / fy) + torch.atan((h - 0.5 - cy) / fy)
        return torch.rad2deg(torch.stack([hfov, vfov], dim=-1))

    def ring_order(self) -> tuple[str, ...]:
        """Camera names in panorama order, left to right: descending optical-axis azimuth.

        Adjacent cameras in this order abut in a 360-degree panorama (the right edge of one image meets the
        left edge of the next). For nuScenes: CAM_BACK, CAM_BACK_LEFT, CAM_FRONT_LEFT, CAM_FRONT,
        CAM_FRONT_RIGHT, CAM_BACK_RIGHT.
        """
        az = self.azimuths().tolist()
        order = sorted(range(len(self)), key=lambda i: -az[i])
        return tuple(self.names[i] for i in order)

    def neighbours(self, name: str) -> tuple[str, str]:
        """The ring neighbours ``(left, right)`` of camera ``name``.

        ``left`` is the next camera counter-clockwise (larger azimuth), ``right`` the next clockwise; the
        ring wraps around. A rig of one camera is its own neighbour.
        """
        ring = self.ring_order()
        i = ring.index(self.names[self.index(name)])
        return ring[(i - 1) % len(ring)], ring[(i + 1) % len(ring)]

    def angular_distance(self, name: str) -> torch.Tensor:
        """Absolute azimuth difference (N,) in degrees, in [0, 180], from camera ``name`` to every camera."""
        az = self.azimuths()
        d = (az - az[self.index(name)]).abs() % 360.0
        return torch.minimum(d, 360.0 - d)

    def fingerprint(self) -> str:
        """A short hash of names, size and calibration: equal rigs give equal fingerprints (cache keys)."""
        h = hashlib.sha1()
        h.update(repr((self.names, self.image_size)).encode())
        h.update(self.intrinsics.detach().double().cpu().numpy().tobytes())
        h.update(self.ego_T_cam.detach().double().cpu().numpy().tobytes())
        return h.hexdigest()[:16]
