"""The emulated Tello camera stream: SITL frames to H.264 (PyAV libx264) in UDP datagrams, like the drone.

Each rendered frame is scaled to 960 x 720, encoded (``ultrafast``, ``zerolatency``: no B-frames;
Annex B; SPS/PPS repeated before every IDR, one IDR a second) and sent as datagrams of at most 1460
bytes; the last datagram of a frame is always shorter than 1460 (a 6-byte access-unit delimiter is
appended when the frame's size is a multiple of 1460), the rule receivers use to find frame ends.
Frames go from a socket bound to the emulator's host, through an optional :class:`sitl.faults.FaultPlan`.
"""

from __future__ import annotations

import heapq
import logging
import socket
import threading
import time
from fractions import Fraction

import numpy as np

from sitl.faults import FaultPlan

log = logging.getLogger(__name__)

WIDTH, HEIGHT = 960, 720
DATAGRAM_BYTES = 1460
_AUD = b"\x00\x00\x00\x01\x09\xf0"


def packetize(unit: bytes, size: int = DATAGRAM_BYTES) -> list[bytes]:
    """An access unit in datagrams of ``size`` bytes, the last one always shorter."""
    if len(unit) % size == 0:
        unit += _AUD
    return [unit[i:i + size] for i in range(0, len(unit), size)]


class H264Encoder:
    """BGR frames of any size to Annex B access units at 960 x 720 (see the module docstring)."""

    def __init__(self, fps: float = 30.0, width: int = WIDTH, height: int = HEIGHT, keyint: int = 30):
        import av

        self._av = av
        self.width, self.height = width, height
        ctx = av.CodecContext.create("libx264", "w")
        ctx.width, ctx.height, ctx.pix_fmt = width, height, "yuv420p"
        ctx.time_base = Fraction(1, int(round(fps)))
        ctx.framerate = Fraction(int(round(fps)), 1)
        ctx.options = {"preset": "ultrafast", "tune": "zerolatency",
                       "x264-params": f"keyint={keyint}:min-keyint={keyint}:repeat-headers=1:annexb=1"}
        ctx.thread_count = 1
        self._ctx = ctx
        self._pts = 0

    def encode(self, bgr: np.ndarray) -> list[bytes]:
        import cv2

        if (bgr.shape[1], bgr.shape[0]) != (self.width, self.height):
            bgr = cv2.resize(bgr, (self.width, self.height), interpolation=cv2.INTER_LINEAR)
        frame = self._av.VideoFrame.from_ndarray(np.ascontiguousarray(bgr), format="bgr24")
        frame.pts = self._pts
        self._pts += 1
        return [bytes(p) for p in self._ctx.encode(frame)]


class VideoSender:
    """A thread that encodes the newest frame from ``source`` (a :class:`sitl.runner.LatestFrame`) and
    sends it to ``target`` whenever ``enabled`` (streamon)."""

    def __init__(self, source, bind_host: str, plan: FaultPlan | None = None, fps: float = 30.0):
        self.source = source
        self.plan = plan
        self.target: tuple[str, int] | None = None
        self.enabled = False
        self.fps = fps
        self.frames_sent = 0
        self.datagrams_sent = 0
        self.encode_ms: list[float] = []
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind((bind_host, 0))
        self._stop = threading.Event()
        self._delayed: list[tuple[float, int, bytes]] = []
        self._n = 0
        self._thread = threading.Thread(target=self._run, name="tello-emulator-video", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=3.0)
        self._sock.close()

    def _send(self, data: bytes) -> None:
        target = self.target
        if target is None:
            return
        if self.plan is None:
            self._sock.sendto(data, target)
            self.datagrams_sent += 1
            return
        now = time.monotonic()
        for delay, d in self.plan.plan(data):
            if delay <= 0:
                self._sock.sendto(d, target)
                self.datagrams_sent += 1
            else:
                self._n += 1
                heapq.heappush(self._delayed, (now + delay, self._n, d))

    def _flush_delayed(self) -> None:
        now = time.monotonic()
        while self._delayed and self._delayed[0][0] <= now and self.target is not None:
            _, _, d = heapq.heappop(self._delayed)
            self._sock.sendto(d, self.target)
            self.datagrams_sent += 1

    def _run(self) -> None:
        encoder = H264Encoder(self.fps)
        while not self._stop.is_set():
            self._flush_delayed()
            frame = self.source.get(0.02)
            if frame is None or not self.enabled or self.target is None:
                continue
            t0 = time.perf_counter()
            try:
                units = encoder.encode(frame.image)
            except Exception:  # a bad frame must not end the stream
                log.exception("encoding a frame failed")
                continue
            self.encode_ms.append((time.perf_counter() - t0) * 1000.0)
            del self.encode_ms[:-1000]
            try:
                for unit in units:
                    for d in packetize(unit):
                        self._send(d)
                self.frames_sent += 1
            except OSError as exc:  # the client went away: keep serving
                log.debug("video send failed: %s", exc)


__all__ = ["DATAGRAM_BYTES", "H264Encoder", "HEIGHT", "VideoSender", "WIDTH", "packetize"]
