"""The simulated camera's timing: exposures at the frame rate, drops, latency and the delivery queue.

:class:`Camera` exposes at every physics step at or after k / fps of sim time (exposures are counted
whether or not the camera streams, so ``seq`` numbers are sim-time slots).  While :attr:`Camera.streaming`
is on (and the world renders) an exposure is rendered (``sitl.render``: MuJoCo offscreen, then the sensor
model), possibly dropped (``drop_prob``), and queued in :attr:`Camera.pending` for delivery
``latency_s`` (+ uniform jitter, never before the previous frame) later; :meth:`Camera.pop_delivered`
hands out the frames whose delivery time has come.  :class:`LatestFrame` is a thread-safe newest-frame slot
for consumers in other threads (``sitl.runner`` frame listeners).  Its random draws come from its own streams, so
rendering never changes the physics.
"""

from __future__ import annotations

import asyncio
import collections
import math
import threading
import time
from dataclasses import dataclass
from typing import Callable

import mujoco
import numpy as np

from companion.geometry import body_from_camera
from companion.errors import StateError
from sitl import render as _render
from sitl.layout import quat_matrix
from sitl.scenarios import CameraConfig

__all__ = ["Camera", "LatestFrame", "RenderedFrame"]


@dataclass(frozen=True)
class RenderedFrame:
    """A camera image (BGR uint8), its exposure time, sequence number and delivery time (sim seconds)."""

    image: np.ndarray
    time_s: float
    seq: int
    delivery_s: float


class Camera:
    """The world's camera over MuJoCo ``model``/``data`` (see the module docstring).

    ``render=False``: no GL context is ever created.  ``frame_buffer`` bounds the frames in flight beyond
    the ones the latency itself holds.
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, camera_name: str, config: CameraConfig,
                 frames_rng: np.random.Generator, sensor_rng: np.random.Generator, *, render: bool = True,
                 frame_buffer: int = 16) -> None:
        self.model, self.data, self.name, self.config = model, data, camera_name, config
        self.render_enabled = bool(render)
        self.streaming = False
        self.renderer: _render.CameraRenderer | None = None
        self._rng = frames_rng
        self._sensor = _render.SensorModel(config, sensor_rng)
        self._period = 1.0 / config.fps
        self.next_exposure_s = 0.0
        self.exposures = 0
        self._last_delivery = -math.inf
        in_flight = int(math.ceil(config.fps * (config.latency_s + config.latency_jitter_s))) + 1
        self.pending: collections.deque[RenderedFrame] = collections.deque(
            maxlen=in_flight + max(1, int(frame_buffer)))
        self.frames_rendered = 0
        self.frames_dropped = 0
        self.render_time_s = 0.0
        self.on_exposure: Callable[[float], None] | None = None

    def expose(self) -> None:
        """An exposure now (the world calls it at the first physics step at or after the next slot)."""
        t = float(self.data.time)
        self.exposures += 1
        self.next_exposure_s = self.exposures * self._period
        seq = self.exposures - 1
        cam = self.config
        if self.on_exposure is not None:
            self.on_exposure(t)
        if not (self.streaming and self.render_enabled):
            return
        if cam.drop_prob > 0 and self._rng.random() < cam.drop_prob:
            self.frames_dropped += 1
            return
        jitter = float(self._rng.uniform(0.0, cam.latency_jitter_s)) if cam.latency_jitter_s > 0 else 0.0
        bgr = self.render_frame(t)
        delivery = max(t + cam.latency_s + jitter, self._last_delivery)
        self._last_delivery = delivery
        self.pending.append(RenderedFrame(bgr, t, seq, delivery))

    def _flow_px_s(self) -> tuple[float, float]:
        """Image motion (u, v) px/s at the image centre from the camera's rotation and translation."""
        d = self.data
        cam = self.config
        rbc = body_from_camera(cam.tilt_rad)  # camera -> body
        w_c = rbc.T @ d.qvel[3:6]
        v_c = (quat_matrix(d.qpos[3:7].tolist()) @ rbc).T @ d.qvel[0:3]
        depth = 1.5
        mdl = cam.model
        return (mdl.fx * (-w_c[1] - v_c[0] / depth), mdl.fy * (w_c[0] - v_c[1] / depth))

    @property
    def sensor(self) -> _render.SensorModel:
        """The sensor model the renders pass through (:meth:`render_frame`)."""
        return self._sensor

    def render_clean(self) -> np.ndarray:
        """Render the camera now, RGB, without the sensor model (for tests and ground truth): the pinhole
        image of the camera's intrinsics, its distortion not applied."""
        img = self.render_pinhole()
        p = self._sensor.render_pad_px
        return img[p:img.shape[0] - p, p:img.shape[1] - p] if p else img

    def render_pinhole(self) -> np.ndarray:
        """Render the camera now, RGB: the pinhole image the sensor model takes, padded for the lens's
        distortion by ``sensor.render_pad_px`` on every side (:func:`sitl.render.pinhole_render_camera`)."""
        if not self.render_enabled:
            raise StateError("this world was built with render=False")
        if self.renderer is None:
            cm = _render.padded_camera(self.config.model, self._sensor.render_pad_px)
            self.renderer = _render.CameraRenderer(self.model, self.name, cm.width, cm.height)
        m, d = self.model, self.data
        mujoco.mj_kinematics(m, d)
        mujoco.mj_camlight(m, d)
        t0 = time.perf_counter()
        img = self.renderer.render(d)
        self.render_time_s += time.perf_counter() - t0
        self.frames_rendered += 1
        return img

    def render_frame(self, t: float | None = None) -> np.ndarray:
        """Render the camera now and apply the sensor model: the BGR image the camera would deliver."""
        rgb = self.render_pinhole()
        return self._sensor.apply(rgb, float(self.data.time) if t is None else t, self._flow_px_s())

    def pop_delivered(self, now: float | None = None) -> list[RenderedFrame]:
        """Frames whose delivery time has come (oldest first), removed from :attr:`pending`."""
        t = float(self.data.time) if now is None else now
        out = []
        while self.pending and self.pending[0].delivery_s <= t + 1e-9:
            out.append(self.pending.popleft())
        return out

    def next_delivery_s(self) -> float:
        """When the next frame will be delivered if streaming (pending one, else next exposure + latency)."""
        if self.pending:
            return self.pending[0].delivery_s
        return self.next_exposure_s + self.config.latency_s

    def release_renderer(self) -> None:
        """Free the GL context (from the thread that rendered last); the next render makes a new one."""
        if self.renderer is not None:
            self.renderer.close()
            self.renderer = None


class LatestFrame:
    """A thread-safe slot that keeps only the newest frame (older undelivered ones are dropped).

    Use ``runner.add_frame_listener(slot.put)``; a consumer calls :meth:`get` (blocking, from a thread)
    or ``await slot.aget(timeout_s)`` (from an asyncio loop).  Both return None on timeout.
    """

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._frame: RenderedFrame | None = None
        self._waiters: list[tuple[asyncio.AbstractEventLoop, asyncio.Future]] = []
        self.dropped = 0

    def put(self, frame: RenderedFrame) -> None:
        with self._cond:
            if self._frame is not None:
                self.dropped += 1
            self._frame = frame
            waiters, self._waiters = self._waiters, []
            self._cond.notify_all()
        for loop, fut in waiters:
            loop.call_soon_threadsafe(_set_if_pending, fut)

    def get_nowait(self) -> RenderedFrame | None:
        with self._cond:
            f, self._frame = self._frame, None
            return f

    def get(self, timeout_s: float) -> RenderedFrame | None:
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while self._frame is None:
                left = deadline - time.monotonic()
                if left <= 0 or not self._cond.wait(left):
                    if self._frame is None:
                        return None
            f, self._frame = self._frame, None
            return f

    async def aget(self, timeout_s: float) -> RenderedFrame | None:
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while True:
            with self._cond:
                if self._frame is not None:
                    f, self._frame = self._frame, None
                    return f
                fut = loop.create_future()
                self._waiters.append((loop, fut))
            left = deadline - loop.time()
            if left <= 0:
                return None
            try:
                await asyncio.wait_for(fut, left)
            except asyncio.TimeoutError:
                with self._cond:
                    f, self._frame = self._frame, None
                return f


def _set_if_pending(fut: asyncio.Future) -> None:
    if not fut.done():
        fut.set_result(None)
