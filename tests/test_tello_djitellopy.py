"""DJITelloPy 2.5, an independent client, flies the emulator: connect, state, video, takeoff, rc, moves,
turns, land.  It is installed for this test only (``pip install --no-deps``; not a project dependency:
its opencv-python would clobber the headless build) and runs in its own process, because it binds
8889, 8890 and 11111 on all addresses for the life of the process.
"""

from __future__ import annotations

import asyncio
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from sitl.tello import TelloEmulator
from tests.tello_net import EMULATOR_HOST

CLIENT = r'''
import json, sys, time
from djitellopy import Tello
t = Tello(host=sys.argv[1]); t.address = (sys.argv[1], int(sys.argv[2]))
out = {}
t.connect()
out["battery"] = t.get_battery(); out["height"] = t.get_height(); out["state_keys"] = sorted(t.get_current_state())
out["query_battery"] = t.query_battery(); out["sdk"] = t.query_sdk_version()
t.streamon()
reader = t.get_frame_read()
t0 = time.time()
while reader.frame.shape != (720, 960, 3) and time.time() - t0 < 15:
    time.sleep(0.05)
out["frame_shape"] = list(reader.frame.shape)
out["frame_std"] = float(reader.frame.std())
t.takeoff(); out["h_after_takeoff"] = t.get_height()
t.send_rc_control(0, 30, 0, 0); time.sleep(1.0); t.send_rc_control(0, 0, 0, 0); time.sleep(0.5)
t.move_forward(30); t.move_up(20); t.rotate_clockwise(90); out["yaw_after_cw"] = t.get_yaw()
t.send_keepalive()
t.land(); out["h_after_land"] = t.get_height()
t.streamoff()
print(json.dumps(out), flush=True)
t.end()
'''


@pytest.fixture(scope="module")
def djitellopy_path(tmp_path_factory) -> Path:
    target = tmp_path_factory.mktemp("djitellopy")
    r = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--quiet", "--target", str(target),
                        "djitellopy==2.5.0"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, f"pip install --no-deps djitellopy failed: {r.stderr[-2000:]}"
    return target


@pytest.mark.slow
async def test_djitellopy_flies_the_emulator(djitellopy_path):
    emu = TelloEmulator("paper-1", host=EMULATOR_HOST, port=0, state_port=8890, video_port=11111)
    await emu.start()
    try:
        env = {**os.environ, "PYTHONPATH": str(djitellopy_path)}
        proc = await asyncio.create_subprocess_exec(sys.executable, "-c", CLIENT, EMULATOR_HOST, str(emu.bound_port),
                                                    stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE,
                                                    env=env)
        try:
            out, err = await asyncio.wait_for(proc.communicate(), 120)
        except asyncio.TimeoutError:
            proc.kill()
            out, err = await proc.communicate()
        motions = list(emu.stats.motions)
        flying = emu.runner.flying
        frames = emu._sender.frames_sent
    finally:
        await emu.stop()
    assert proc.returncode == 0, err.decode()[-3000:]
    r = json.loads(out.decode().strip().splitlines()[-1])
    print(f"\nDJITelloPy against the emulator: {r}; drone executed {motions}; {frames} video frames")
    assert r["battery"] == 100 and r["query_battery"] == 100 and str(r["sdk"]) == "20"
    assert {"pitch", "roll", "yaw", "vgx", "h", "bat", "baro", "agz", "mid", "mpry"} <= set(r["state_keys"])
    assert r["frame_shape"] == [720, 960, 3] and r["frame_std"] > 5          # a real picture, not zeros
    assert r["h_after_takeoff"] > 20 and r["h_after_land"] <= 5
    assert 80 <= r["yaw_after_cw"] <= 100
    assert motions == ["takeoff", "forward 30", "up 20", "cw 90", "land"] and not flying
    assert emu.stats.rc >= 2 and frames > 30
