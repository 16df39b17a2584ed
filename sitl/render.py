"""The simulated camera: MuJoCo offscreen rendering with exact pinhole intrinsics, plus a sensor model.

**Backend.**  Headless on the CPU: EGL unless ``MUJOCO_GL=osmesa`` (Mesa's EGL with llvmpipe needs no
display; importing ``sitl`` sets ``MUJOCO_GL=egl`` if it is unset); :func:`gl_context_class` falls back to OSMesa when EGL cannot be loaded
(only possible if PyOpenGL has not been bound to EGL yet in this process; otherwise set ``MUJOCO_GL=osmesa``
before the first import).  Shadows, reflections, skybox, fog and multisampling are off, and textures are
sampled bilinearly from the nearest mipmap (see :meth:`CameraRenderer._set_texture_filter`).  Each
:class:`CameraRenderer` owns its GL context; call :meth:`CameraRenderer.close` (``World.close`` does).

**Intrinsics.**  MuJoCo cameras can carry intrinsics: ``resolution``, ``sensorsize``, ``focalpixel`` and
``principalpixel`` (an offset of the optical axis from the image centre).  Measured with MuJoCo 4.0.1 (the
frustum MuJoCo builds, ``mjvGLCamera.frustum_*``): the optical axis lands at OpenGL pixel coordinate
(W/2 - px, H/2 - py) from the top-left corner, i.e. a positive offset moves it left and up.  OpenCV
pixel centres are at integer coordinates and OpenGL's at +0.5, so for a :class:`CameraModel`
(fx, fy, cx, cy)::

    principalpixel = (W/2 - (cx + 0.5), H/2 - (cy + 0.5)),  focalpixel = (fx, fy)

(:func:`mujoco_camera_attributes`).  ``tests/test_sitl_render.py`` checks rendered entrance edges
against ``CameraModel.project`` within 1 px.  Lens distortion (``CameraModel.dist``) is applied after
rendering by remapping a pinhole image rendered wider than the camera's own (:func:`pinhole_render_camera`:
padded on every side so that every distorted pixel's source lies in it, as a real lens's image has no
black corners).

**Sensor model** (:class:`SensorModel`): exposure gain (random jitter and/or a slow auto-exposure),
optional linear motion blur from the image motion during the exposure, Gaussian noise (from a bank of
pre-drawn noise images, randomly offset per frame, so noise costs ~1 ms), output BGR ``uint8``.
"""

from __future__ import annotations

import math
import os
import sys

import cv2
import mujoco
import numpy as np

from companion.geometry import CameraModel
from companion.errors import InvalidArgument, RenderUnavailable, StateError

__all__ = [
    "CameraRenderer",
    "SensorModel",
    "gl_backend",
    "gl_context_class",
    "mujoco_camera_attributes",
    "pinhole_render_camera",
]

#: Pixel pitch used for MuJoCo's ``sensorsize`` (any value works: only focal / pitch matters).
PIXEL_PITCH_M = 1.0e-5

_GL_CLASS = None
_GL_NAME = ""


def gl_context_class():
    """The GLContext class for offscreen rendering: EGL (default) or OSMesa, per ``MUJOCO_GL``.

    Raises RuntimeError naming the Debian packages when neither works.
    """
    global _GL_CLASS, _GL_NAME
    if _GL_CLASS is not None:
        return _GL_CLASS
    want = os.environ.get("MUJOCO_GL", "egl").lower().strip() or "egl"
    order = ["osmesa"] if want == "osmesa" else ["egl", "osmesa"]
    errors = []
    for name in order:
        if name == "osmesa" and errors:
            # PyOpenGL binds one platform per process: only fall back if OpenGL was not loaded for EGL.
            if "OpenGL.GL" in sys.modules and os.environ.get("PYOPENGL_PLATFORM", "") == "egl":
                break
            os.environ["PYOPENGL_PLATFORM"] = "osmesa"
        try:
            if name == "egl":
                from mujoco.egl import GLContext as cls  # type: ignore[no-redef]
            else:
                from mujoco.osmesa import GLContext as cls  # type: ignore[no-redef]
            probe = cls(8, 8)
            probe.free()
        except Exception as exc:  # noqa: BLE001 - any failure means: try the next backend
            errors.append((name, exc))
            continue
        _GL_CLASS, _GL_NAME = cls, name
        return cls
    detail = "; ".join(f"{n}: {e}" for n, e in errors)
    raise RenderUnavailable("no headless OpenGL backend for MuJoCo rendering (" + detail + "). Install the Debian "
                       "packages libegl1 libegl-mesa0 libgl1-mesa-dri (EGL) or libosmesa6 (OSMesa), or set "
                       "MUJOCO_GL=osmesa before starting Python.")


def gl_backend() -> str:
    """The name of the backend in use ('egl' or 'osmesa'), creating it if needed."""
    gl_context_class()
    return _GL_NAME


def _distorted(camera: CameraModel) -> bool:
    return bool(camera.dist) and any(abs(d) > 0 for d in camera.dist)


def _undistort_map(camera: CameraModel) -> np.ndarray:
    """H x W x 2: for each pixel of the distorted image, where it lies in the pinhole image of ``camera``."""
    w, h = camera.width, camera.height
    u, v = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    pts = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2)
    return cv2.undistortPoints(pts, camera.K, camera.dist_coeffs, P=camera.K).reshape(h, w, 2)


def _pad_px(camera: CameraModel, und: np.ndarray) -> int:
    """The padding (px on every side) that holds the source of every distorted pixel of ``und``
    (:func:`_undistort_map`), 2 px to spare."""
    over = max(float(-und[..., 0].min()), float(und[..., 0].max() - (camera.width - 1)),
               float(-und[..., 1].min()), float(und[..., 1].max() - (camera.height - 1)), 0.0)
    return int(math.ceil(over)) + 2


def padded_camera(camera: CameraModel, pad_px: int) -> CameraModel:
    """``camera``'s pinhole intrinsics on an image ``pad_px`` wider on every side (``camera`` at 0)."""
    if pad_px == 0:
        return camera
    return CameraModel(camera.fx, camera.fy, camera.cx + pad_px, camera.cy + pad_px, camera.width + 2 * pad_px,
                       camera.height + 2 * pad_px)


def pinhole_render_camera(camera: CameraModel) -> tuple[CameraModel, int]:
    """The pinhole camera to render for ``camera`` and its padding (px on every side): ``camera`` itself
    (pad 0) without distortion; with it, the same intrinsics on an image wider and taller by twice the
    padding, which holds the source of every distorted pixel (2 px to spare)."""
    pad = _pad_px(camera, _undistort_map(camera)) if _distorted(camera) else 0
    return padded_camera(camera, pad), pad


def mujoco_camera_attributes(camera: CameraModel) -> dict[str, str]:
    """MJCF ``<camera>`` attributes that make MuJoCo render exactly the pinhole ``camera`` (no distortion)."""
    w, h = camera.width, camera.height
    px = w / 2.0 - (camera.cx + 0.5)
    py = h / 2.0 - (camera.cy + 0.5)
    return {
        "resolution": f"{w} {h}",
        "sensorsize": f"{w * PIXEL_PITCH_M:.9g} {h * PIXEL_PITCH_M:.9g}",
        "focalpixel": f"{camera.fx!r} {camera.fy!r}",
        "principalpixel": f"{px!r} {py!r}",
    }


class CameraRenderer:
    """Renders one model camera to an RGB ``uint8`` H x W x 3 array (top row first).

    ``hidden_groups`` are geom groups not drawn (the world puts collision geoms in group 3 and the
    vehicle's own hull in group 4).
    """

    def __init__(self, model: mujoco.MjModel, camera_name: str, width: int, height: int,
                 hidden_groups: tuple[int, ...] = (3, 4, 5), max_geom: int = 400,
                 texture_filter: str = "bilinear") -> None:
        self._gl = None
        self._ctx = None
        cls = gl_context_class()
        self.width, self.height = int(width), int(height)
        self.model = model
        self.camera_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera_name)
        if self.camera_id < 0:
            raise InvalidArgument(f"camera {camera_name!r} is not in the model")
        if self.width > model.vis.global_.offwidth or self.height > model.vis.global_.offheight:
            raise InvalidArgument("the model's offscreen buffer is smaller than the camera image")
        self._gl = cls(self.width, self.height)
        self._gl.make_current()
        self._ctx = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100.value)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._ctx)
        self.texture_filter = self._set_texture_filter(texture_filter)
        self._scene = mujoco.MjvScene(model=model, maxgeom=max_geom)
        for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION,
                     mujoco.mjtRndFlag.mjRND_SKYBOX, mujoco.mjtRndFlag.mjRND_FOG,
                     mujoco.mjtRndFlag.mjRND_HAZE):
            self._scene.flags[flag] = 0
        self._option = mujoco.MjvOption()
        for g in range(len(self._option.geomgroup)):
            self._option.geomgroup[g] = 0 if g in hidden_groups else 1
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._camera.fixedcamid = self.camera_id
        self._rect = mujoco.MjrRect(0, 0, self.width, self.height)
        self._buf = np.empty((self.height, self.width, 3), np.uint8)
        self._catmask = mujoco.mjtCatBit.mjCAT_ALL.value

    def _set_texture_filter(self, mode: str) -> str:
        """'bilinear' samples the nearest mipmap level bilinearly (GL_LINEAR_MIPMAP_NEAREST): about 30 %
        faster than MuJoCo's trilinear default on llvmpipe (3.6 vs 5.2 ms per 480 x 360 frame on one
        core) at the cost of faint mip-level seams.  'trilinear' keeps MuJoCo's setting."""
        if mode == "trilinear":
            return mode
        if mode != "bilinear":
            raise InvalidArgument("texture_filter must be 'bilinear' or 'trilinear'")
        try:
            from OpenGL import GL

            for tid in list(self._ctx.texture[:self.model.ntex]):
                GL.glBindTexture(GL.GL_TEXTURE_2D, int(tid))
                GL.glTexParameteri(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_MIN_FILTER, GL.GL_LINEAR_MIPMAP_NEAREST)
            GL.glBindTexture(GL.GL_TEXTURE_2D, 0)
        except Exception:  # noqa: BLE001 - an optimisation only
            return "trilinear"
        return mode

    @property
    def closed(self) -> bool:
        return self._ctx is None

    def render(self, data: mujoco.MjData) -> np.ndarray:
        """Render the camera for the kinematics currently in ``data`` (call ``mj_kinematics`` and
        ``mj_camlight`` first if ``qpos`` changed since the last forward pass).  Returns a new array."""
        if self._ctx is None:
            raise StateError("the renderer is closed: make a new one")
        self._gl.make_current()
        mujoco.mjv_updateScene(self.model, data, self._option, None, self._camera, self._catmask,
                               self._scene)
        mujoco.mjr_render(self._rect, self._scene, self._ctx)
        mujoco.mjr_readPixels(self._buf, None, self._rect, self._ctx)
        return self._buf[::-1].copy()

    def close(self) -> None:
        """Free the GL resources (safe to call twice)."""
        if self._ctx is not None:
            if self._gl is not None:
                self._gl.make_current()
            self._ctx.free()
            self._ctx = None
        if self._gl is not None:
            self._gl.free()
            self._gl = None

    def __enter__(self) -> "CameraRenderer":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:  # pragma: no cover - best effort at interpreter exit
        try:
            self.close()
        except Exception:  # noqa: BLE001
            pass


class SensorModel:
    """Turns a clean RGB render into what the camera delivers: BGR with blur, gain, noise and compression.

    ``config`` is a :class:`sitl.scenarios.CameraConfig`; ``rng`` a ``numpy.random.Generator`` used for
    nothing else (so rendering never changes the physics' random streams).
    """

    def __init__(self, config, rng: np.random.Generator, bank: int = 6) -> None:
        self.config = config
        self.rng = rng
        m: CameraModel = config.model
        self.gain = 1.0
        self._log_jitter = 0.0
        self._last_t: float | None = None
        h, w = m.height, m.width
        self._pad = 16
        self._bank = bank
        self._noise: list[np.ndarray] | None = None  # drawn on first use (worlds without a camera skip it)
        self._maps = None
        self.render_pad_px = 0  # px on every side of the renders apply() takes (pinhole_render_camera)
        if _distorted(m):
            # for each distorted output pixel, where it comes from in the (padded) pinhole render
            und = _undistort_map(m)
            self.render_pad_px = _pad_px(m, und)
            und += self.render_pad_px
            self._maps = (und[..., 0].astype(np.float32), und[..., 1].astype(np.float32))

    def apply(self, rgb: np.ndarray, t_s: float, flow_px_s: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
        """The delivered BGR image for the clean render ``rgb`` exposed at ``t_s`` (the pinhole render of
        :func:`pinhole_render_camera`'s camera: padded by :attr:`render_pad_px` when the lens distorts).

        ``flow_px_s`` is the image motion (u, v) in pixels per second near the image centre, used for the
        motion blur over ``exposure_time_s``.
        """
        c = self.config
        img = rgb
        if self._maps is not None:
            img = cv2.remap(img, self._maps[0], self._maps[1], cv2.INTER_LINEAR, borderValue=(0, 0, 0))
        if c.motion_blur:
            du, dv = flow_px_s[0] * c.exposure_time_s, flow_px_s[1] * c.exposure_time_s
            length = math.hypot(du, dv)
            if length >= 0.75:
                n = int(math.ceil(length)) | 1
                k = np.zeros((n, n), np.float32)
                ctr = (n - 1) / 2.0
                steps = max(2, 2 * n)
                for i in range(steps):
                    a = i / (steps - 1) - 0.5
                    k[int(round(ctr + a * dv)), int(round(ctr + a * du))] += 1.0
                k /= k.sum()
                img = cv2.filter2D(img, -1, k, borderType=cv2.BORDER_REPLICATE)
        if c.blur_sigma_px > 0.05:
            img = cv2.GaussianBlur(img, (0, 0), c.blur_sigma_px)
        dt = 0.0 if self._last_t is None else max(0.0, t_s - self._last_t)
        self._last_t = t_s
        if c.gain_jitter_std > 0:
            # random walk in log gain, pulled back toward 0 with a 2 s time constant
            self._log_jitter += -self._log_jitter * min(1.0, dt / 2.0) + float(self.rng.normal(0, c.gain_jitter_std))
        if c.auto_exposure:
            mean = float(img[::8, ::8].mean()) * self.gain + 1e-3
            err = math.log(c.auto_exposure_target_dn / mean)
            self.gain *= math.exp(err * min(1.0, dt / c.auto_exposure_time_constant_s))
            self.gain = min(4.0, max(0.25, self.gain))
        g = self.gain * math.exp(self._log_jitter)
        if abs(g - 1.0) > 1e-6:
            img = cv2.convertScaleAbs(img, alpha=g)
        bgr = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
        if c.noise_std_dn > 0:
            if self._noise is None:
                m = c.model
                self._noise = [np.clip(np.round(self.rng.normal(0.0, c.noise_std_dn, (m.height + self._pad,
                                                                                     m.width + self._pad, 3))),
                                       -127, 127).astype(np.int16) for _ in range(self._bank)]
            bank = self._noise[int(self.rng.integers(len(self._noise)))]
            oy, ox = int(self.rng.integers(self._pad)), int(self.rng.integers(self._pad))
            h, w = bgr.shape[:2]
            bgr = cv2.add(bgr, bank[oy:oy + h, ox:ox + w], dtype=cv2.CV_8U)
        if c.jpeg_quality > 0:  # the video link's compression
            ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(c.jpeg_quality)])
            if ok:
                bgr = cv2.imdecode(buf, cv2.IMREAD_COLOR)
        return bgr
