"""Acceptance: ``companion fly --vehicle udpin://... --camera sim --json`` flies the whole passage against
the scripted PX4 and ArduPilot autopilots (real MAVSDK in the companion process, real UDP)."""

from __future__ import annotations

import asyncio
import json
import os
import sys
from pathlib import Path

import pytest

from sitl.mavlink import AutopilotServer
from tests.mavlink_helpers import free_udp_port

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
async def test_companion_fly_passes_through_against_the_scripted_autopilot(autopilot, tmp_path):
    port = free_udp_port()
    async with AutopilotServer(autopilot, "paper-1", target=("127.0.0.1", port)) as server:
        env = dict(os.environ, PYTHONPATH=str(ROOT), MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
        proc = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "companion", "fly", "--vehicle", f"udpin://0.0.0.0:{port}", "--camera", "sim",
            "--json", "--no-video", "--out", str(tmp_path / "flight"), stdout=asyncio.subprocess.PIPE,
            stderr=asyncio.subprocess.PIPE, env=env)
        try:
            out, err = await asyncio.wait_for(proc.communicate(), 150)
        finally:
            if proc.returncode is None:
                proc.kill()
                await proc.wait()
        summary = server.autopilot.summary()
    assert proc.returncode == 0, err.decode()[-2000:]
    report = json.loads(out.decode().strip().splitlines()[-1])
    assert report["success"] and report["phase"] == "LAND", report
    assert report["vehicle"].startswith(f"mavlink {autopilot}")
    assert summary["collisions"] == 0 and summary["passed_through"], summary
    assert summary["setpoints"]["rate_hz"] >= 20, summary["setpoints"]
    assert not summary["flying"] and not summary["armed"]
