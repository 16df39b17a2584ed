"""The acceptance flight: `companion fly --vehicle tello://127.0.0.2:PORT` against `python -m sitl.tello`.

Two processes on loopback, real UDP, real H.264, paced to the wall clock: the whole mission must succeed
and the emulator's ground truth must show no contact.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.tello_net import EMULATOR_HOST, free_udp_port

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_companion_fly_flies_the_whole_mission_on_the_emulator(tmp_path):
    port = free_udp_port(EMULATOR_HOST)
    state_port, video_port = free_udp_port(), free_udp_port()
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""),
           "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    emu = subprocess.Popen([sys.executable, "-m", "sitl.tello", "--host", EMULATOR_HOST, "--port", str(port),
                            "--state-port", str(state_port), "--video-port", str(video_port),
                            "--truth", str(tmp_path / "truth.json")],
                           cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = emu.stdout.readline()  # "tello emulator listening on HOST:PORT"
        assert f"listening on {EMULATOR_HOST}:{port}" in line, (line, emu.stderr.read() if emu.poll() else "")
        t0 = time.monotonic()
        fly = subprocess.run([sys.executable, "-m", "companion", "fly", "--vehicle",
                              f"tello://{EMULATOR_HOST}:{port}?state_port={state_port}&video_port={video_port}",
                              "--json", "--no-video", "--out", str(tmp_path / "flight")],
                             cwd=ROOT, env=env, capture_output=True, text=True, timeout=240)
        wall_s = time.monotonic() - t0
    finally:
        emu.send_signal(signal.SIGINT)
        try:
            out, err = emu.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            emu.kill()
            out, err = emu.communicate()
    assert fly.returncode == 0, (fly.stdout[-2000:], fly.stderr[-3000:])
    report = json.loads(fly.stdout)
    truth = json.loads((tmp_path / "truth.json").read_text())
    print(f"\nemulated Tello flight: {report['duration_s']:.1f} s (wall {wall_s:.1f} s), latency p50 "
          f"{report['latency_ms_p50']} ms p99 {report['latency_ms_p99']} ms; truth {truth}")
    assert report["success"] is True and report["phase"] == "LAND", report
    assert report["vehicle"].startswith(f"tello {EMULATOR_HOST}:{port}")
    assert truth["collisions"] == 0 and truth["passed_through"] is True, truth
    assert truth["flying"] is False and truth["auto_lands"] == 0
    # every motion once: take off, land; in, the half turn and out flown on rc (the mission's own tracked
    # moves and turn)
    assert [m.split()[0] for m in truth["motions"]] == ["takeoff", "land"], truth["motions"]
    assert report["latency_ms_p50"] is not None and report["ticks"] > 100
