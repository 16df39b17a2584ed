"""Acceptance: ``companion fly --vehicle udpin://... --camera sim --json`` flies the whole passage against
the scripted PX4 and ArduPilot autopilots (real MAVSDK in the companion process, real UDP)."""

from __future__ import annotations

import json

import pytest

from sitl.mavlink import AutopilotServer
from tests.mavlink_helpers import companion_fly, free_udp_port


@pytest.mark.slow
@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
async def test_companion_fly_passes_through_against_the_scripted_autopilot(autopilot, tmp_path):
    port = free_udp_port()
    async with AutopilotServer(autopilot, "paper-1", target=("127.0.0.1", port)) as server:
        rc, out, err = await companion_fly("--vehicle", f"udpin://0.0.0.0:{port}", "--camera", "sim", "--json",
                                           "--no-video", "--out", str(tmp_path / "flight"), timeout_s=150)
        summary = server.autopilot.summary()
    assert rc == 0, err.decode()[-2000:]
    report = json.loads(out.decode().strip().splitlines()[-1])
    assert report["success"] and report["phase"] == "LAND", report
    assert report["vehicle"].startswith(f"mavlink {autopilot}")
    assert summary["collisions"] == 0 and summary["passed_through"], summary
    assert summary["setpoints"]["rate_hz"] >= 20, summary["setpoints"]
    assert not summary["flying"] and not summary["armed"]
