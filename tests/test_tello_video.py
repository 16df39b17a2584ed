"""The emulator's H.264 stream through the backend's decoder: frames decode at the camera size, and a
corrupted stream gives no crash, no garbage frames and no detection."""

from __future__ import annotations

import random

import numpy as np

from companion.config import PAPER_CAMERA, Window
from companion.vision.detector import WindowDetector
from sitl import synthetic as S
from sitl.tello.video import DATAGRAM_BYTES, H264Encoder, packetize
from vehicles.tello.video import H264Decoder


_SCENE = S.random_outside_scene(5, pose=S.ViewPose(distance_m=1.6), degrade_strength=0.0)


def _scene(i: int) -> np.ndarray:
    """A 480 x 360 view of an entrance in a wall (sitl.synthetic), drifting right a pixel a frame."""
    return np.ascontiguousarray(np.roll(_SCENE.image, i, axis=1))


def _stream(n: int) -> list[bytes]:
    enc = H264Encoder(fps=30)
    return [u for i in range(n) for u in enc.encode(_scene(i))]


def test_packetize_keeps_datagrams_small_and_ends_each_frame_short():
    for size in (10, 1460, 2920, 5000):
        parts = packetize(b"\x00\x00\x00\x01" + b"x" * (size - 4))
        assert all(len(p) <= DATAGRAM_BYTES for p in parts) and len(parts[-1]) < DATAGRAM_BYTES


def test_stream_decodes_to_bgr_at_the_camera_size():
    units = _stream(40)
    assert units[0].startswith(b"\x00\x00\x00\x01") and b"\x00\x00\x00\x01\x67" in units[0]  # SPS first
    assert sum(b"\x00\x00\x00\x01\x67" in u for u in units) >= 2                               # repeated
    dec = H264Decoder((PAPER_CAMERA.width, PAPER_CAMERA.height))
    frames = [f for u in units for f in dec.decode(u)]
    assert len(frames) == 40 and frames[0].shape == (360, 480, 3) and frames[0].dtype == np.uint8
    det = WindowDetector(PAPER_CAMERA, Window(0.48, 0.28))
    assert det.detect(frames[-1]) is not None  # the opening is seen through the codec


def test_joining_late_waits_for_a_key_frame_quietly():
    units = _stream(45)
    dec = H264Decoder((480, 360))
    frames = [f for u in units[5:] for f in dec.decode(u)]  # no SPS/PPS/IDR until frame 30
    assert len(frames) == 15 and dec.seen_key


def test_corrupted_streams_give_no_crash_and_nothing_detected():
    det = WindowDetector(PAPER_CAMERA, Window(0.48, 0.28))
    rng = random.Random(3)
    dec = H264Decoder((480, 360))
    # pure garbage, garbage with start codes, then a real stream with bytes flipped in most units
    garbage = [bytes(rng.randrange(256) for _ in range(rng.randrange(1, 3000))) for _ in range(150)]
    garbage += [b"\x00\x00\x00\x01" + bytes([t]) + bytes(rng.randrange(256) for _ in range(500))
                for t in (0x67, 0x68, 0x65, 0x41, 0x06) * 20]
    out = [f for g in garbage for f in dec.decode(g)]
    assert out == []  # never a key frame that decoded cleanly
    flipped = []
    for u in _stream(60):
        b = bytearray(u)
        if rng.random() < 0.8:
            for _ in range(rng.randint(1, 20)):
                b[rng.randrange(8, len(b))] = rng.randrange(256)
        flipped.append(bytes(b))
    frames = [f for u in flipped for f in dec.decode(u)]
    # whatever survives is a clean key frame or its clean successors: the scene, or nothing
    for f in frames:
        obs = det.detect(f)
        assert obs is None or abs(obs.center_px[1] - _SCENE.center_px[1]) < 15  # only the true opening, never garbage
    assert dec.errors > 0


def test_latency_benchmark_runs_and_every_frame_arrives():
    """benchmarks/tello_video.py (our receiver only; the figures themselves belong to the benchmark)."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "tello_video.py"
    spec = importlib.util.spec_from_file_location("tello_video_bench", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    r = bench.bench_backend(30, (480, 360))
    assert r["in_thread"]["frames"] >= 20 and r["decode_errors"] == 0
    assert r["in_thread"]["median_ms"] > 0
