"""``companion doctor``: dependencies, the sim camera and a MAVLink link to the scripted autopilot."""

from __future__ import annotations

import asyncio
import json
import os
import sys
from pathlib import Path

from sitl.mavlink import AutopilotServer
from tests.mavlink_helpers import free_udp_port

ROOT = Path(__file__).resolve().parents[1]


async def _doctor(*args: str) -> tuple[int, dict]:
    env = dict(os.environ, PYTHONPATH=str(ROOT), MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    proc = await asyncio.create_subprocess_exec(sys.executable, "-m", "companion", "doctor", "--json", *args,
                                                stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE,
                                                env=env)
    out, err = await asyncio.wait_for(proc.communicate(), 90)
    return proc.returncode, json.loads(out.decode().strip().splitlines()[-1])


async def test_doctor_reports_camera_link_autopilot_and_rates():
    port = free_udp_port()
    async with AutopilotServer("ardupilot", "paper-1", target=("127.0.0.1", port)):
        rc, report = await _doctor("--vehicle", f"udpin://127.0.0.1:{port}", "--camera", "sim", "--seconds", "1.5")
    checks = {c["name"]: c for c in report["checks"]}
    assert rc == 0 and report["ok"], report
    assert checks["import mavsdk"]["status"] == "ok" and checks["link"]["status"] == "ok"
    assert "480 x 360" in checks["camera"]["detail"]
    assert checks["autopilot"]["detail"].startswith("ardupilot: mode") and "disarmed" in checks["autopilot"]["detail"]
    rates = checks["telemetry rates"]
    assert rates["status"] == "ok" and "position_velocity_ned" in rates["detail"], rates


async def test_doctor_says_what_to_check_without_an_autopilot():
    port = free_udp_port()
    rc, report = await _doctor("--vehicle", f"udpin://127.0.0.1:{port}?connect_timeout_s=1", "--seconds", "0.5")
    link = next(c for c in report["checks"] if c["name"] == "link")
    assert rc == 1 and not report["ok"]
    assert link["status"] == "fail" and "heartbeat" in link["detail"] and link["fix"]
