"""Video latency of the Tello backend beside DJITelloPy's frame reader, on the same emulated stream.

    python benchmarks/tello_video.py [--frames 300] [--json] [--no-djitellopy]

The emulator's encoder (:mod:`sitl.tello.video`, libx264 zerolatency, 960 x 720, 30 fps, 1460-byte
datagrams) sends frames that carry their index in a row of black/white blocks, from 127.0.0.2 to a port on
127.0.0.1.  For each receiver it reports, per frame, milliseconds from the send of the frame's last
datagram to the moment a BGR (DJITelloPy: RGB) array of that frame is available:

* ``backend``: :class:`vehicles.tello.video.VideoReceiver` (decoded on the short last datagram), timed
  in its thread, and also as seen by a 1 kHz poller of ``latest`` (the same way DJITelloPy is timed);
  ``backend_resized`` adds the resize to 480 x 360 the mission uses;
``polled_after_2s`` leaves out the first 2 s of the stream (PyAV's ``udp://`` input probes and buffers
while it opens).

* ``djitellopy``: DJITelloPy 2.5's ``BackgroundFrameRead`` (PyAV ``udp://`` input), its ``frame``
  polled at 1 kHz.  Needs ``pip install --no-deps djitellopy`` (not a project dependency).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import socket
import sys
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sitl.tello.video import H264Encoder, packetize  # noqa: E402

SENDER = "127.0.0.2"
BITS = 12
BLOCK = 40


def _free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def _frame(i: int, base: np.ndarray) -> np.ndarray:
    img = np.roll(base, 3 * i, axis=1).copy()
    for b in range(BITS):
        img[0:BLOCK, b * BLOCK:(b + 1) * BLOCK] = 255 if (i >> b) & 1 else 0
    return img


def _index(img: np.ndarray) -> int:
    h, w = img.shape[:2]
    s = BLOCK * h // 720  # block size at this resolution
    return sum(1 << b for b in range(BITS) if img[s // 2, b * s + s // 2].mean() > 127)


def _send_stream(port: int, n: int, sent: dict[int, float], stop: threading.Event, fps: float = 30.0) -> None:
    enc = H264Encoder(fps)
    rng = np.random.default_rng(0)
    base = (rng.random((720, 960, 3)) * 255).astype(np.uint8)
    import cv2

    base = cv2.GaussianBlur(base, (0, 0), 6)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((SENDER, 0))
    t_next = time.monotonic()
    for i in range(1, n + 1):
        if stop.is_set():
            break
        units = enc.encode(_frame(i, base))
        for u in units:
            for d in packetize(u):
                sock.sendto(d, ("127.0.0.1", port))
        sent[i] = time.monotonic()
        t_next += 1.0 / fps
        time.sleep(max(0.0, t_next - time.monotonic()))
    sock.close()


def _poll(get_frame, sent: dict[int, float], stop: threading.Event) -> list[float]:
    """1 kHz poll of a receiver's newest-frame slot; latency per new frame, ms."""
    out: list[float] = []
    last = None
    while not stop.is_set():
        f = get_frame()
        if f is not None and f is not last:
            last = f
            t = time.monotonic()
            i = _index(f)
            if i in sent:
                out.append((t - sent[i]) * 1000.0)
        time.sleep(0.001)
    return out


def _stats(xs: list[float]) -> dict[str, float | int]:
    if not xs:
        return {"frames": 0}
    a = np.asarray(xs)
    return {"frames": int(a.size), "median_ms": round(float(np.median(a)), 2), "p99_ms": round(float(np.percentile(a, 99)), 2)}


def bench_backend(n: int, size: tuple[int, int] | None) -> dict:
    from vehicles.tello.video import VideoReceiver

    async def run() -> dict:
        port = _free_port()
        rx = VideoReceiver(SENDER, "127.0.0.1", port, size)
        rx.start()
        sent: dict[int, float] = {}
        stop = threading.Event()
        exact: list[float] = []
        seen: set[int] = set()

        def on_frame() -> object:
            f = rx.latest
            if f is not None and f.seq not in seen:
                seen.add(f.seq)
                i = _index(f.image)
                if i in sent:
                    exact.append((f.decoded_s - sent[i]) * 1000.0)
            return None if f is None else f.image

        poll_box: list[list[float]] = []
        poller = threading.Thread(target=lambda: poll_box.append(_poll(on_frame, sent, stop)))
        poller.start()
        tx = threading.Thread(target=_send_stream, args=(port, n, sent, stop))
        tx.start()
        await asyncio.to_thread(tx.join)
        await asyncio.sleep(0.3)
        stop.set()
        poller.join()
        rx.stop()
        # the first frames include the stream's opening (decoder set-up), as for DJITelloPy below
        return {"in_thread": _stats(exact[5:]), "polled": _stats(poll_box[0][5:]),
                "polled_after_2s": _stats(poll_box[0][60:]),
                "decode_errors": rx.stats.decode_errors}

    return asyncio.run(run())


def bench_djitellopy(n: int) -> dict:
    from djitellopy.tello import BackgroundFrameRead

    port = _free_port()
    sent: dict[int, float] = {}
    stop = threading.Event()
    tx = threading.Thread(target=_send_stream, args=(port, n, sent, stop))
    tx.start()  # PyAV's udp:// input needs packets to open
    reader = BackgroundFrameRead(None, f"udp://@0.0.0.0:{port}")
    reader.start()
    box: list[list[float]] = []
    poller = threading.Thread(target=lambda: box.append(_poll(lambda: reader.frame, sent, stop)))
    poller.start()
    tx.join()
    time.sleep(0.5)
    stop.set()
    poller.join()
    reader.stopped = True
    xs = box[0][5:]  # the first frames include the stream's opening
    return {"polled": _stats(xs), "polled_after_2s": _stats(box[0][60:])}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--frames", type=int, default=300)
    p.add_argument("--json", action="store_true")
    p.add_argument("--no-djitellopy", action="store_true")
    args = p.parse_args(argv)
    report: dict = {"frames_sent": args.frames, "resolution": "960x720", "fps": 30,
                    "backend": bench_backend(args.frames, None),
                    "backend_resized": bench_backend(args.frames, (480, 360))}
    if not args.no_djitellopy:
        try:
            report["djitellopy"] = bench_djitellopy(args.frames)
        except ImportError:
            report["djitellopy"] = "not installed: pip install --no-deps djitellopy"
    if args.json:
        print(json.dumps(report))
    else:
        for k, v in report.items():
            print(f"{k:16s} {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
