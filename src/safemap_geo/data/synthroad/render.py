"""Rendering of a scene into every camera of a rig: one ground raster per scene, warped per camera.

Pipeline (all uint8, OpenCV):

1. ground raster (``Hr x Wr``, ``resolution`` m/px) in the BEV layout of
   :class:`~safemap_geo.geometry.BevGrid` (row 0 at ``x = +extent_x``, column 0 at ``y = +extent_y``): grass,
   sidewalk band, road surface, kerb stones, repair patches, vehicle contact shadows, anti-aliased markings (a
   minimum width of ``min_marking_px`` raster pixels keeps thin lines visible), then a process-wide noise
   texture;
2. per camera: ``cv2.warpPerspective`` of the raster by the ground-plane homography (raster cell ->
   pixel; z = 0 in the ego frame), blended with a sky gradient above the horizon and distance haze below it;
3. 3D occluders (:mod:`~.occluders`), then a per-sample exposure / gamma / white-balance curve
   with a small per-camera gain jitter, and sensor grain.

Per-rig maps (homographies, ray elevations, ground distances and depths, haze weights) are computed once per
renderer.

Depth (:meth:`SceneRenderer.render_views` with ``depth_stride``; :mod:`~.depth`): per camera, the camera z
(metres) of what each pixel shows (the ground, the occluder face the image shows, none for the sky), as the
minimum valid depth per ``stride x stride`` patch, 0 where a patch shows only sky.
"""

from __future__ import annotations

import threading

import cv2
import numpy as np
import shapely

from safemap_geo.data.depth_targets import min_pool_depth, to_target
from safemap_geo.data.synthroad.depth import face_sample_step, pool_face_depth
from safemap_geo.data.synthroad.occluders import draw_faces, scene_faces
from safemap_geo.data.synthroad.scene import Scene
from safemap_geo.data.synthroad.textures import crop, grain_texture, noise_texture
from safemap_geo.geometry import CameraRig

__all__ = ["SceneRenderer", "ground_homographies"]

_SHIFT = 3
_HAZE_LEVELS = 11
_HAZE_RANGE = (0.002, 0.012)  # haze densities (1/m) are quantised to _HAZE_LEVELS cached weight maps


def ground_homographies(
    intrinsics: np.ndarray, cam_T_ego: np.ndarray, extent: tuple[float, float], resolution: float
) -> np.ndarray:
    """Homographies (N, 3, 3) from raster pixels ``(col, row, 1)`` to image pixels ``(u, v, 1)``.

    The raster has row 0 at ``x = +extent[0]`` and column 0 at ``y = +extent[1]`` (cell centres at
    ``x = ex - (row + 0.5) res``, ``y = ey - (col + 0.5) res``); the ground is the plane z = 0 of the ego
    frame, so ``pixel ~ K [r1 r2 t] (x, y, 1)`` with ``[R | t] = cam_T_ego``.
    """
    ex, ey = extent
    A = np.array(
        [
            [0.0, -resolution, ex - 0.5 * resolution],
            [-resolution, 0.0, ey - 0.5 * resolution],
            [0.0, 0.0, 1.0],
        ]
    )
    M = cam_T_ego[:, :3][:, :, [0, 1, 3]]  # (N, 3, 3) = [r1 r2 t]
    return intrinsics @ M @ A


class SceneRenderer:
    """Renders :class:`~safemap_geo.data.synthroad.scene.Scene` objects for one rig.

    Args:
        rig: the cameras (any rig; images of ``rig.image_size``).
        resolution: ground raster resolution (m/px).
        extent: raster half sizes (x, y) in metres around the ego.
        texture_strength: multiplier of the ground texture contrast (0 = flat colours).
        lighting_jitter: multiplier of the exposure / gamma / white-balance jitter (0 = nominal lighting).
        sensor_noise: multiplier of the sensor grain.
        haze: distance haze on/off.
        min_marking_px: minimum marking width in raster pixels.
    """

    def __init__(
        self,
        rig: CameraRig,
        resolution: float = 0.1,
        extent: tuple[float, float] = (60.0, 40.0),
        texture_strength: float = 1.0,
        lighting_jitter: float = 1.0,
        sensor_noise: float = 1.0,
        haze: bool = True,
        min_marking_px: int = 2,
    ) -> None:
        if not isinstance(rig, CameraRig):
            raise ValueError(f"rig must be a CameraRig, got {type(rig).__name__}")
        for name, v in (
            ("resolution", resolution),
            ("texture_strength", texture_strength),
            ("lighting_jitter", lighting_jitter),
            ("sensor_noise", sensor_noise),
        ):
            if not np.isfinite(v) or v < 0 or (name == "resolution" and v == 0):
                raise ValueError(
                    f"{name} must be a finite number {'> 0' if name == 'resolution' else '>= 0'}, got {v}"
                )
        self.rig = rig
        self.resolution = float(resolution)
        self.extent = (float(extent[0]), float(extent[1]))
        self.raster_shape = (round(2 * self.extent[0] / resolution), round(2 * self.extent[1] / resolution))
        self.texture_strength = float(texture_strength)
        self.lighting_jitter = float(lighting_jitter)
        self.sensor_noise = float(sensor_noise)
        self.haze = bool(haze)
        self.min_marking_px = int(max(1, min_marking_px))
        self.K = rig.intrinsics.detach().double().cpu().numpy()
        self.cam_T_ego = rig.cam_T_ego.detach().double().cpu().numpy()
        self.ego_T_cam = rig.ego_T_cam.detach().double().cpu().numpy()
        if (self.ego_T_cam[:, 2, 3] <= 0.05).any():
            raise ValueError("SceneRenderer: every camera must be mounted above the ground (ego z > 0.05 m)")
        self.H = ground_homographies(self.K, self.cam_T_ego, self.extent, self.resolution)
        self._pixel_maps()
        self._haze_cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._ground_pooled: dict[int, np.ndarray] = {}  # stride -> (N, h_d, w_d) float32, inf: sky
        self._local = threading.local()

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state.pop("_local", None)
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._local = threading.local()

    # ------------------------------------------------------------------ per-rig maps
    def _pixel_maps(self) -> None:
        """Per-rig maps, stacked over the cameras as (N * H, W) images so one OpenCV call serves all views."""
        h, w = self.rig.image_size
        u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        pix = np.stack([u, v, np.ones_like(u)], axis=-1)  # (H, W, 3)
        n = len(self.rig)
        hr, wr = self.raster_shape
        self._dist = np.empty((n * h, w), dtype=np.float32)
        self._ground_depth = np.empty((n * h, w), dtype=np.float32)  # camera z of the ground point, inf: sky
        self._sky_t = np.empty((n * h, w, 3), dtype=np.uint8)
        mapx = np.empty((n * h, w), dtype=np.float32)
        mapy = np.empty((n * h, w), dtype=np.float32)
        for i in range(n):
            rows = slice(i * h, (i + 1) * h)
            d = pix @ np.linalg.inv(self.K[i]).T @ self.ego_T_cam[i, :3, :3].T  # ego-frame ray directions
            dz = d[..., 2]
            horiz = np.hypot(d[..., 0], d[..., 1])
            elev = np.degrees(np.arctan2(dz, horiz))
            height = self.ego_T_cam[i, 2, 3]
            ground = dz < -1e-9
            with np.errstate(divide="ignore", invalid="ignore"):
                dist = np.where(ground, height / -dz * horiz, np.inf)
            self._dist[rows] = np.minimum(dist, 1e6)
            with np.errstate(divide="ignore", invalid="ignore"):
                self._ground_depth[rows] = np.where(ground, height / -dz, np.inf)  # d has camera z = 1
            self._sky_t[rows] = np.round(np.clip(elev / 30.0, 0.0, 1.0) * 255.0).astype(np.uint8)[..., None]
            # raster coordinates of every pixel's ground point (the inverse homography); sky -> off the raster
            q = pix @ np.linalg.inv(self.H[i]).T
            with np.errstate(divide="ignore", invalid="ignore"):
                col, row = q[..., 0] / q[..., 2], q[..., 1] / q[..., 2]
            col = np.where(ground & np.isfinite(col), col, -16.0)
            row = np.where(ground & np.isfinite(row), row, -16.0)
            mapx[rows] = np.clip(col, -16.0, wr + 16.0)
            mapy[rows] = np.clip(row, -16.0, hr + 16.0)
        self._map1, self._map2 = cv2.convertMaps(mapx, mapy, cv2.CV_16SC2)
        self._ground = self._dist < 1e6
        # per camera: rows [0, r0) hold no ground pixel (pure sky: no warp, no blend); rows [r0, H) are mixed
        has_ground = self._ground.reshape(n, h, w).any(axis=2)
        self._first_ground_row = [int(np.argmax(g)) if g.any() else h for g in has_ground]

    def _haze_weights(self, density: float) -> tuple[np.ndarray, np.ndarray]:
        """Blend weights (N * H, W, 3) uint8 (255 = 1) of the ground and of the sky/haze colour for a
        density."""
        lo, hi = _HAZE_RANGE
        level = int(np.clip(round((density - lo) / (hi - lo) * (_HAZE_LEVELS - 1)), 0, _HAZE_LEVELS - 1))
        if level not in self._haze_cache:
            dens = lo + (hi - lo) * level / (_HAZE_LEVELS - 1)
            if self.haze:
                a = np.where(self._ground, 1.0 - np.exp(-self._dist.astype(np.float64) * dens), 1.0)
            else:  # keep a short blend at the horizon so far ground fades into the sky
                a = np.where(self._ground, np.clip((self._dist - 150.0) / 150.0, 0.0, 1.0), 1.0)
            a8 = np.repeat(np.round(a * 255.0).astype(np.uint8)[..., None], 3, axis=2)
            self._haze_cache[level] = (255 - a8, a8)
        return self._haze_cache[level]

    # ------------------------------------------------------------------ ground raster
    def _to_px(self, xy: np.ndarray) -> np.ndarray:
        """Ego (x, y) (..., 2) -> fixed-point raster pixel (col, row) int32 with ``_SHIFT`` fractional
        bits."""
        ex, ey = self.extent
        col = (ey - xy[..., 1]) / self.resolution - 0.5
        row = (ex - xy[..., 0]) / self.resolution - 0.5
        return np.round(np.stack([col, row], axis=-1) * (1 << _SHIFT)).astype(np.int32)

    def _fill_geom(self, img: np.ndarray, geom, colour) -> None:
        polys = (
            [geom]
            if geom.geom_type == "Polygon"
            else [g for g in getattr(geom, "geoms", []) if g.geom_type == "Polygon"]
        )
        rings = []
        for p in polys:
            rings.append(self._to_px(shapely.get_coordinates(p.exterior)))
            rings += [self._to_px(shapely.get_coordinates(r)) for r in p.interiors]
        if rings:
            cv2.fillPoly(img, rings, colour, cv2.LINE_AA, _SHIFT)

    def _thickness(self, width_m: float) -> int:
        return max(self.min_marking_px, int(round(width_m / self.resolution)))

    def ground_raster(self, scene: Scene, out: np.ndarray | None = None) -> np.ndarray:
        """The scene's ground raster (Hr, Wr, 3) uint8 RGB, written into ``out`` when given."""
        app = scene.appearance
        rng = np.random.default_rng(app.wear_seed)
        hr, wr = self.raster_shape
        if out is not None and (
            out.shape != (hr, wr, 3) or out.dtype != np.uint8 or not out.flags.c_contiguous
        ):
            raise ValueError(f"ground_raster: out must be a contiguous ({hr}, {wr}, 3) uint8 array")
        img = np.empty((hr, wr, 3), dtype=np.uint8) if out is None else out
        cv2.rectangle(img, (0, 0), (wr, hr), app.grass, -1)  # much faster than numpy broadcasting
        if scene.sidewalk_width > 0:
            self._fill_geom(img, scene.road_area.buffer(scene.sidewalk_width, quad_segs=4), app.sidewalk)
        self._fill_geom(img, scene.road_area, app.asphalt)
        patch = tuple(int(np.clip(c + app.patch_shift, 0, 255)) for c in app.asphalt)
        if app.patches:
            cv2.fillPoly(img, [self._to_px(p) for p in app.patches], patch, cv2.LINE_AA, _SHIFT)
        area = scene.road_area
        rings = [area.exterior, *area.interiors] if area.geom_type == "Polygon" else []
        if rings:
            cv2.polylines(
                img,
                [self._to_px(shapely.get_coordinates(r)) for r in rings],
                True,
                app.kerb,
                self._thickness(scene.kerb_width),
                cv2.LINE_AA,
                _SHIFT,
            )
        shadow = tuple(int(c * 0.45) for c in app.asphalt)
        for v in scene.vehicles:
            if v.z0 < 0.5:
                fp = np.asarray(v.footprint)
                c = fp.mean(axis=0)
                cv2.fillConvexPoly(img, self._to_px(c + 1.08 * (fp - c)), shadow, cv2.LINE_AA, _SHIFT)
        self._draw_markings(img, scene, rng)
        strength = 0.55 * self.texture_strength * app.texture_strength
        if strength > 0:
            tex = crop(noise_texture(), (hr, wr), app.texture_offset)
            cv2.addWeighted(img, 1.0, tex, strength, -128.0 * strength, dst=img)
        return img

    def _worn(self, colour, asphalt, level: float) -> tuple[int, int, int]:
        return tuple(int(round(c * (1 - level) + a * level)) for c, a in zip(colour, asphalt))

    def _draw_markings(self, img: np.ndarray, scene: Scene, rng: np.random.Generator) -> None:
        asphalt = scene.appearance.asphalt
        wear_levels = np.array([0.0, 0.15, 0.35])
        for d in scene.dividers:
            pts = np.asarray(d.pts, dtype=np.float64)
            th = self._thickness(d.width)
            if d.style == "dashed":
                seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
                cum = np.concatenate([[0.0], np.cumsum(seg)])
                period = d.dash[0] + d.dash[1]
                starts = np.arange(-(d.phase % period), cum[-1], period)
                ends = np.minimum(starts + d.dash[0], cum[-1])
                starts = np.maximum(starts, 0.0)
                ok = ends - starts > 0.3
                starts, ends = starts[ok], ends[ok]
                if starts.size == 0:
                    continue
                a = np.stack([np.interp(starts, cum, pts[:, 0]), np.interp(starts, cum, pts[:, 1])], axis=1)
                b = np.stack([np.interp(ends, cum, pts[:, 0]), np.interp(ends, cum, pts[:, 1])], axis=1)
                segs = self._to_px(np.stack([a, b], axis=1))  # (D, 2, 2)
                lv = rng.choice(3, size=len(segs), p=[0.6, 0.25, 0.15])
                for k in range(3):
                    sel = segs[lv == k]
                    if len(sel):
                        cv2.polylines(
                            img,
                            list(sel),
                            False,
                            self._worn(d.colour, asphalt, wear_levels[k]),
                            th,
                            cv2.LINE_AA,
                            _SHIFT,
                        )
            else:
                level = float(wear_levels[rng.choice(3, p=[0.6, 0.25, 0.15])])
                colour = self._worn(d.colour, asphalt, level)
                if d.style == "double":
                    tangent = np.gradient(pts, axis=0)
                    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True) + 1e-12
                    normal = np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)
                    off = 0.5 * max(d.width, th * self.resolution) + 0.07
                    lines = [self._to_px(pts + off * normal), self._to_px(pts - off * normal)]
                else:
                    lines = [self._to_px(pts)]
                cv2.polylines(img, lines, False, colour, th, cv2.LINE_AA, _SHIFT)
        if scene.stripes:
            white = self._worn((235, 235, 230), asphalt, float(rng.choice([0.0, 0.1, 0.25])))
            cv2.fillPoly(img, [self._to_px(s) for s in scene.stripes], white, cv2.LINE_AA, _SHIFT)

    # ------------------------------------------------------------------ cameras
    def _tone_luts(self, scene: Scene, rng: np.random.Generator) -> list[np.ndarray]:
        app = scene.appearance
        j = self.lighting_jitter
        gain = 2.0 ** (0.35 * j * app.exposure)
        gamma = max(0.3, 1.0 + 0.15 * j * app.gamma)
        wb = 1.0 + 0.06 * j * np.asarray(app.white_balance)
        x = np.arange(256, dtype=np.float64) / 255.0
        luts = []
        for _ in range(len(self.rig)):
            g = gain * (1.0 + 0.06 * j * app.camera_gain_jitter * rng.uniform(-1.0, 1.0))
            curve = np.clip(255.0 * g * wb[None, :] * (x[:, None] ** gamma), 0, 255)
            luts.append(np.round(curve).astype(np.uint8).reshape(256, 1, 3))
        return luts

    def render(self, scene: Scene, raster: np.ndarray | None = None) -> np.ndarray:
        """Images (N, H, W, 3) uint8 RGB of every camera of the rig, in ``rig.names`` order."""
        return self.render_views(scene, raster)[0]

    def render_views(
        self, scene: Scene, raster: np.ndarray | None = None, depth_stride: int | None = None
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """``(images (N, H, W, 3) uint8, depth)``; with ``depth_stride`` s, depth is (N, ceil(H / s),
        ceil(W / s)) float16 metres (module docstring), else None."""
        if depth_stride is not None and (
            isinstance(depth_stride, bool) or int(depth_stride) != depth_stride or depth_stride < 1
        ):
            raise ValueError(f"render: depth_stride must be an integer >= 1 or None, got {depth_stride!r}")
        if scene.appearance is None:
            raise ValueError("render: the scene has no appearance (use generate_scene)")
        app = scene.appearance
        if raster is None:
            scratch = getattr(self._local, "raster", None)
            if scratch is None:  # reused between calls (per thread): no page faults on a fresh 3 MB buffer
                scratch = self._local.raster = np.empty((*self.raster_shape, 3), dtype=np.uint8)
            raster = self.ground_raster(scene, out=scratch)
        rng = np.random.default_rng(app.wear_seed + 1)
        h, w = self.rig.image_size
        n = len(self.rig)
        sky = np.linspace(np.asarray(app.sky_horizon, float), np.asarray(app.sky_zenith, float), 256)
        sky_lut = np.round(sky).astype(np.uint8).reshape(256, 1, 3)
        w_ground, w_sky = self._haze_weights(app.haze_density)
        faces = (
            scene_faces(scene, app.sun_azimuth, app.sun_elevation)
            if (scene.vehicles or scene.poles or scene.facades)
            else None
        )
        luts = self._tone_luts(scene, rng)
        grain = 0.25 * self.sensor_noise
        tex = grain_texture() if grain > 0 else None
        stack = np.empty((n * h, w, 3), dtype=np.uint8)
        for i in range(n):
            a, b, c = i * h, i * h + self._first_ground_row[i], (i + 1) * h
            if b > a:  # sky only
                cv2.LUT(self._sky_t[a:b], sky_lut, dst=stack[a:b])
            if c > b:  # ground * (1 - haze) + sky * haze, in uint8 (faster than cv2.blendLinear)
                ground = cv2.remap(
                    raster,
                    self._map1[b:c],
                    self._map2[b:c],
                    cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_REPLICATE,
                )
                cv2.multiply(ground, w_ground[b:c], dst=ground, scale=1.0 / 255.0)
                sky_img = cv2.LUT(self._sky_t[b:c], sky_lut)
                cv2.multiply(sky_img, w_sky[b:c], dst=sky_img, scale=1.0 / 255.0)
                cv2.add(ground, sky_img, dst=stack[b:c])
        dens = app.haze_density if self.haze else 0.0
        depth = None if depth_stride is None else self.ground_depth(int(depth_stride)).copy()
        for i in range(n):
            view = stack[i * h : (i + 1) * h]  # contiguous rows: OpenCV draws into it in place
            ids = None if depth is None or faces is None else np.zeros((h, w), dtype=np.int32)
            if faces is not None:
                draw_faces(view, faces, self.K[i], self.cam_T_ego[i], app.sky_horizon, dens, ids=ids)
            if ids is not None:
                s = int(depth_stride)
                pool_face_depth(depth[i], ids, faces, self.K[i], self.cam_T_ego[i], s, face_sample_step(s))
            cv2.LUT(view, luts[i], dst=view)
        if tex is not None:
            noise = crop(tex, (n * h, w), (int(rng.integers(0, 1 << 20)), int(rng.integers(0, 1 << 20))))
            cv2.addWeighted(stack, 1.0, noise, grain, -128.0 * grain, dst=stack)
        out = stack.reshape(n, h, w, 3)
        if depth is None:
            return out, None
        return out, to_target(depth)

    def ground_depth(self, stride: int) -> np.ndarray:
        """The ground plane's depth targets (N, ceil(H / s), ceil(W / s)) float32 of the rig (inf: sky),
        cached per stride."""
        if stride not in self._ground_pooled:
            h, w = self.rig.image_size
            full = self._ground_depth.reshape(len(self.rig), h, w)
            self._ground_pooled[stride] = min_pool_depth(full, stride)
        return self._ground_pooled[stride]
