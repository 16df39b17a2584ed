"""The Tello's H.264 video (UDP 11111) decoded with PyAV in its own thread; the newest frame only.

The drone sends a raw Annex B stream split into datagrams of 1460 bytes; a shorter datagram ends an
access unit (the rule of the official sample and tello_ros), so each frame is decoded as soon as its last
datagram arrives, without waiting for the next start code.  Each decoded frame is converted to BGR, resized
to the camera model's size and stamped with the arrival time of its last datagram on ``clock``.

Garbage never becomes a frame: decoder errors before the first SPS/PPS/IDR are expected and counted
quietly; after any decode error (or a frame FFmpeg marks corrupt, or an access unit that overflows) frames
are dropped until the next key frame decodes cleanly.
"""

from __future__ import annotations

import asyncio
import logging
import socket
import threading
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

log = logging.getLogger(__name__)

#: Datagram payload size of the drone's video; a shorter datagram ends a frame.
DATAGRAM_BYTES = 1460
#: An access unit larger than this is dropped (a lost short datagram merged several frames).
MAX_ACCESS_UNIT = 1 << 20


@dataclass(frozen=True, eq=False)
class DecodedFrame:
    image: np.ndarray      # BGR uint8, resized
    time_s: float          # arrival of the last datagram, on ``clock``
    decoded_s: float       # when decoding finished, on ``clock``
    seq: int


@dataclass
class VideoStats:
    datagrams: int = 0
    bytes: int = 0
    foreign: int = 0
    access_units: int = 0
    frames: int = 0
    decode_errors: int = 0
    dropped_frames: int = 0
    oversize_units: int = 0


class H264Decoder:
    """Access units in, clean BGR frames out (see the module docstring).  Not thread-safe; one owner."""

    def __init__(self, size: tuple[int, int] | None = None):
        import av
        import av.codec.context

        self._av = av
        self.size = size
        self._codec = av.CodecContext.create("h264", "r")
        self._codec.flags = int(av.codec.context.Flags.low_delay)   # no frame reordering delay
        self.need_key = True
        self.seen_key = False
        self.errors = 0
        self.dropped = 0

    def decode(self, unit: bytes) -> list[np.ndarray]:
        av = self._av
        try:
            frames = self._codec.decode(av.Packet(unit))
        except (av.error.FFmpegError, ValueError) as exc:
            self.errors += 1
            self.need_key = True
            if self.seen_key:
                log.debug("H.264 decode error (dropping frames until the next key frame): %s", exc)
            return []
        out = []
        for f in frames:
            if getattr(f, "is_corrupt", False):
                self.need_key = True
                self.dropped += 1
                continue
            if self.need_key:
                if not f.key_frame:
                    self.dropped += 1
                    continue
                self.need_key = False
                self.seen_key = True
            out.append(self._bgr(f))
        return out

    def _bgr(self, frame) -> np.ndarray:
        import cv2

        img = frame.to_ndarray(format="bgr24")
        if self.size is not None and (img.shape[1], img.shape[0]) != self.size:
            img = cv2.resize(img, self.size, interpolation=cv2.INTER_AREA)
        return img


class VideoReceiver:
    """Receives, reassembles and decodes the stream in a thread; :meth:`next_frame` awaits newer frames."""

    def __init__(self, host: str, local_host: str, local_port: int, size: tuple[int, int] | None,
                 clock: Callable[[], float] = time.monotonic, datagram_bytes: int = DATAGRAM_BYTES):
        self.host = host
        self.local = (local_host, local_port)
        self.size = size
        self.clock = clock
        self.datagram_bytes = datagram_bytes
        self.stats = VideoStats()
        self.latest: DecodedFrame | None = None
        self._sock: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._event: asyncio.Event | None = None
        self.failure: BaseException | None = None

    def start(self) -> None:
        from vehicles.base import VehicleConnectionError

        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
        try:
            sock.bind(self.local)
        except OSError as exc:
            sock.close()
            raise VehicleConnectionError(f"cannot bind the Tello video port {self.local[0]}:{self.local[1]} "
                                         f"({exc}); close the program that holds it") from exc
        sock.settimeout(0.2)
        self._sock = sock
        self._loop = asyncio.get_running_loop()
        self._event = asyncio.Event()
        self._thread = threading.Thread(target=self._run, name="tello-video", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def _notify(self) -> None:
        if self._event is not None:
            self._event.set()

    def _run(self) -> None:
        try:
            self._receive_loop()
        except BaseException as exc:  # never silently: the frames() consumer raises it
            log.exception("the Tello video thread failed")
            self.failure = exc
        finally:
            if self._loop is not None and not self._loop.is_closed():
                try:
                    self._loop.call_soon_threadsafe(self._notify)
                except RuntimeError:
                    pass

    def _receive_loop(self) -> None:
        decoder = H264Decoder(self.size)
        chunks: list[bytes] = []
        pending = 0
        seq = 0
        sock = self._sock
        assert sock is not None
        while not self._stop.is_set():
            try:
                data, addr = sock.recvfrom(65536)
            except socket.timeout:
                continue
            except OSError:
                if self._stop.is_set():
                    return
                raise
            if addr[0] != self.host:
                self.stats.foreign += 1
                continue
            t = self.clock()
            self.stats.datagrams += 1
            self.stats.bytes += len(data)
            chunks.append(data)
            pending += len(data)
            if pending > MAX_ACCESS_UNIT:
                self.stats.oversize_units += 1
                decoder.need_key = True
                chunks, pending = [], 0
                continue
            if len(data) >= self.datagram_bytes:
                continue
            unit = b"".join(chunks)
            chunks, pending = [], 0
            self.stats.access_units += 1
            for img in decoder.decode(unit):
                seq += 1
                self.latest = DecodedFrame(img, t, self.clock(), seq)
                self.stats.frames += 1
                if self._loop is not None:
                    self._loop.call_soon_threadsafe(self._notify)
            self.stats.decode_errors = decoder.errors
            self.stats.dropped_frames = decoder.dropped

    async def next_frame(self, after_seq: int, timeout_s: float) -> DecodedFrame | None:
        """The newest frame with ``seq > after_seq``, or None after ``timeout_s`` without one."""
        assert self._event is not None
        deadline = time.monotonic() + timeout_s
        while True:
            if self.failure is not None:
                from vehicles.base import VehicleConnectionError

                raise VehicleConnectionError(f"the Tello video decoder stopped: {self.failure!r}")
            f = self.latest
            if f is not None and f.seq > after_seq:
                return f
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            self._event.clear()
            try:
                await asyncio.wait_for(self._event.wait(), min(left, 0.25))
            except asyncio.TimeoutError:
                pass


__all__ = ["DATAGRAM_BYTES", "DecodedFrame", "H264Decoder", "VideoReceiver", "VideoStats"]
