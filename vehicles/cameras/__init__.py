"""Camera sources for vehicles without a camera of their own (MAVLink): ``companion fly --camera SOURCE``.

=====================  ================================================================================
SOURCE                 what
=====================  ================================================================================
``0``, ``/dev/video0``  a V4L2 device (OpenCV ``VideoCapture``)
``rtsp://...``,         a network stream or a video file (OpenCV/FFmpeg)
``udp://...``, FILE
``picamera2``           the Raspberry Pi camera through picamera2 (``pip install '...[pi]'``)
``sim[:SCENARIO]``      frames rendered by the SITL world from the vehicle's reported pose
=====================  ================================================================================

Every source keeps only its newest frame (a reader thread or task), stamps it on the vehicle clock
(``time.monotonic()`` for real vehicles) and raises :class:`vehicles.base.VehicleTimeout` when nothing
arrives for ``timeout_s``.  :func:`open_camera` picks the source from the text.
"""

from __future__ import annotations

import abc
import asyncio
import logging
import threading
import time
from typing import Any, AsyncIterator

import numpy as np

from companion.config import CameraModel
from companion.errors import ConfigError
from vehicles.base import Frame, VehicleConnectionError, VehicleTimeout

log = logging.getLogger(__name__)

#: Seconds without a frame after which ``frames()`` raises VehicleTimeout.
FRAME_TIMEOUT_S = 3.0


class CameraSource(abc.ABC):
    """A camera: ``await open(vehicle)``, ``async for f in frames()``, ``await close()``."""

    #: The camera model if the source knows it (sim does), else None (use the mission config's).
    model: CameraModel | None = None
    name: str = "camera"

    @abc.abstractmethod
    async def open(self, vehicle: Any) -> None:
        """Start capturing; ``vehicle`` gives the clock (and, for ``sim``, the pose)."""

    @abc.abstractmethod
    async def close(self) -> None:
        """Stop capturing; safe to call twice."""

    @abc.abstractmethod
    def frames(self) -> AsyncIterator[Frame]:
        """Newest frame per pull (see the module docstring)."""


class ThreadedCamera(CameraSource):
    """A source whose blocking reader runs in a thread and keeps the newest frame (OpenCV, picamera2)."""

    def __init__(self, timeout_s: float = FRAME_TIMEOUT_S) -> None:
        self.timeout_s = float(timeout_s)
        self._latest: Frame | None = None
        self._seq = 0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._error: str | None = None
        self.measured_fps: float | None = None

    @abc.abstractmethod
    def _start(self) -> None:
        """Open the device (in the caller's thread; raise VehicleConnectionError with what to check)."""

    @abc.abstractmethod
    def _read(self) -> np.ndarray | None:
        """Block for the next BGR image; None on a failed read."""

    def _release(self) -> None:
        """Free the device."""

    async def open(self, vehicle: Any) -> None:
        await asyncio.get_running_loop().run_in_executor(None, self._start)
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=f"camera-{self.name}", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        failures = 0
        t_first, n = None, 0
        while not self._stop.is_set():
            try:
                img = self._read()
            except Exception as exc:  # a driver error: report through frames(), keep trying
                self._error, img = str(exc), None
            now = time.monotonic()
            if img is None or not isinstance(img, np.ndarray) or img.ndim != 3 or img.shape[2] != 3:
                failures += 1
                time.sleep(min(0.5, 0.01 * failures))
                continue
            failures = 0
            t_first = now if t_first is None else t_first
            n += 1
            if now > t_first:
                self.measured_fps = (n - 1) / (now - t_first)
            with self._lock:
                self._latest = Frame(image=img, time_s=now, seq=self._seq)
                self._seq += 1
        self._release()

    async def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            await asyncio.get_running_loop().run_in_executor(None, self._thread.join, 2.0)
            self._thread = None

    async def frames(self) -> AsyncIterator[Frame]:  # type: ignore[override]
        last_seq = -1
        waited_since = time.monotonic()
        while True:
            with self._lock:
                f = self._latest
            if f is not None and f.seq > last_seq:
                last_seq = f.seq
                waited_since = time.monotonic()
                yield f
                continue
            if time.monotonic() - waited_since > self.timeout_s:
                extra = f" ({self._error})" if self._error else ""
                raise VehicleTimeout(f"camera {self.name}: no frame for {self.timeout_s:.1f} s{extra}; check the "
                                     f"device or stream")
            await asyncio.sleep(0.004)


class OpenCVCamera(ThreadedCamera):
    """A V4L2 device index/path, a stream URL or a file, read by OpenCV."""

    def __init__(self, source: str, *, width: int | None = None, height: int | None = None,
                 fps: float | None = None, timeout_s: float = FRAME_TIMEOUT_S) -> None:
        super().__init__(timeout_s)
        self.source = source
        self.name = source
        self.size = (width, height)
        self.fps = fps
        self._cap = None

    def _start(self) -> None:
        import cv2

        src: Any = int(self.source) if self.source.isdigit() else self.source
        api = cv2.CAP_V4L2 if isinstance(src, int) or str(src).startswith("/dev/video") else cv2.CAP_ANY
        cap = cv2.VideoCapture(src, api)
        if not cap.isOpened():
            raise VehicleConnectionError(f"camera {self.source!r} does not open: check the device exists "
                                         f"(v4l2-ctl --list-devices), the user is in the 'video' group, or the "
                                         f"stream URL plays (ffplay URL)")
        cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)
        if self.size[0] and self.size[1]:
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, self.size[0])
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, self.size[1])
        if self.fps:
            cap.set(cv2.CAP_PROP_FPS, self.fps)
        self._cap = cap

    def _read(self) -> np.ndarray | None:
        ok, img = self._cap.read()
        return img if ok else None

    def _release(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None


class Picamera2Camera(ThreadedCamera):
    """The Raspberry Pi camera (libcamera) through picamera2, BGR at the mission's resolution."""

    name = "picamera2"

    def __init__(self, width: int = 480, height: int = 360, timeout_s: float = FRAME_TIMEOUT_S) -> None:
        super().__init__(timeout_s)
        self.size = (int(width), int(height))
        self._cam = None

    def _start(self) -> None:
        try:
            from picamera2 import Picamera2  # type: ignore[import-not-found]
        except ImportError as exc:
            raise VehicleConnectionError("picamera2 is not installed: on Raspberry Pi OS, "
                                         "sudo apt install python3-picamera2 (64-bit OS)") from exc
        cam = Picamera2()
        # "RGB888" in picamera2 is B, G, R in memory: OpenCV's BGR
        cam.configure(cam.create_video_configuration(main={"size": self.size, "format": "RGB888"},
                                                     buffer_count=2))
        cam.start()
        self._cam = cam

    def _read(self) -> np.ndarray | None:
        return self._cam.capture_array("main")

    def _release(self) -> None:
        if self._cam is not None:
            self._cam.stop()
            self._cam.close()
            self._cam = None


def open_camera(source: str, *, config: Any = None) -> CameraSource:
    """The camera source SOURCE names (see the module docstring); ConfigError for an empty one."""
    if not isinstance(source, str) or not source.strip():
        raise ConfigError("--camera needs a SOURCE: a V4L2 device (0, /dev/video0), a stream URL, picamera2 "
                          "or sim[:SCENARIO]")
    text = source.strip()
    cam_cfg = getattr(config, "camera", None)
    w = getattr(cam_cfg, "width", 480)
    h = getattr(cam_cfg, "height", 360)
    if text == "sim" or text.startswith("sim:"):
        from vehicles.cameras.sim import SimCamera

        return SimCamera(text.partition(":")[2] or "paper-1")
    if text == "picamera2":
        return Picamera2Camera(w, h)
    return OpenCVCamera(text, width=w, height=h)


__all__ = ["CameraSource", "OpenCVCamera", "Picamera2Camera", "ThreadedCamera", "open_camera"]
