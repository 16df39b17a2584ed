"""The MAVLink backend (real MAVSDK 4.x) against the scripted autopilot, on loopback ports of its own."""

from __future__ import annotations

import asyncio
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sitl.mavlink import AutopilotServer
from tests.mavlink_helpers import free_udp_port
from vehicles.base import BodyVelocity, CommandRejected, NotFlying, VehicleTimeout
from vehicles.mavlink import MavlinkVehicle

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(params=["px4", "ardupilot"])
async def flight(request):
    port = free_udp_port()
    server = AutopilotServer(request.param, "paper-1", target=("127.0.0.1", port))
    await server.start()
    vehicle = MavlinkVehicle(f"udpin://127.0.0.1:{port}", connect_timeout_s=5)
    try:
        yield server, vehicle
    finally:
        await vehicle.close()
        await server.stop()


async def test_arm_takeoff_fly_move_turn_land(flight):
    server, v = flight
    ap = server.autopilot
    await v.connect()
    assert v.profile.name == ap.flavour.name
    with pytest.raises(NotFlying):
        await v.send_velocity(BodyVelocity(0.2))
    await v.takeoff(1.0)
    tel = v.telemetry()
    assert tel.flying and abs(-tel.position_ned_m[2] - 1.0) < 0.1
    assert ap.mode == ap.flavour.offboard_mode
    # body-velocity setpoints at a camera-like 30 Hz for 2 s: forward and a yaw rate
    t0 = ap.now()
    start = v.telemetry().position_ned_m
    t_start = v.clock()
    while v.clock() - t_start < 2.0:
        await v.send_velocity(BodyVelocity(0.4, 0.0, 0.0, math.radians(10)))
        await asyncio.sleep(1 / 30)
    stats = ap.setpoint_stats(t0 + 0.2, ap.now())
    moved = v.telemetry().position_ned_m[0] - start[0]
    assert 0.4 < moved < 1.0
    # the stream's contract, not a speed: ~30 Hz, and no gap that reaches the backend's dead-man or the
    # autopilot's setpoint-loss failsafe (a loaded machine stretches gaps to ~350 ms; harmless below these)
    assert stats["rate_hz"] >= 20, stats
    assert stats["interval_max_ms"] < 1000 * min(v.setpoint_timeout_s, ap.flavour.offboard_loss_s), stats
    assert v.deadman_trips == 0
    # moves by local position feedback
    await v.hold()
    p0 = v.telemetry().position_ned_m
    yaw = v.telemetry().yaw_rad
    await v.move_relative(0.5, -0.3, -0.1, 0.3)
    p1 = v.telemetry().position_ned_m
    c, s = math.cos(yaw), math.sin(yaw)
    want = (p0[0] + 0.5 * c + 0.3 * s, p0[1] + 0.5 * s - 0.3 * c, p0[2] - 0.1)
    assert math.dist(p1, want) < 0.08
    y0 = v.telemetry().yaw_rad
    await v.turn(math.pi / 2, math.radians(60))
    turned = (v.telemetry().yaw_rad - y0 + math.pi) % (2 * math.pi) - math.pi
    assert abs(math.degrees(turned) - 90) < 2.5
    with pytest.raises(CommandRejected):
        await v.move_relative(1.0, 0.0, 0.0, 50.0)
    await v.land()
    assert not v.telemetry().flying and not v.state.armed
    assert server.runner.state().collisions == 0
    # and again: the landing left ArduCopter in LAND, where it does not arm (the backend asks for GUIDED)
    assert ap.mode == ap.flavour.land_mode
    await v.takeoff(1.0)
    assert v.telemetry().flying and ap.mode == ap.flavour.offboard_mode
    assert not [e for e in ap.summary()["events"] if "arming denied" in e[1]]
    await v.land()


async def test_deadman_hovers_when_the_mission_stops_sending(flight):
    server, v = flight
    await v.connect()
    await v.takeoff(1.0)
    await v.send_velocity(BodyVelocity(0.5))
    await asyncio.sleep(v.setpoint_timeout_s + 0.4)
    sp = server.autopilot.setpoint
    assert sp is not None and sp.velocity == (0.0, 0.0, 0.0), sp  # the backend streams hover now
    assert v.deadman_trips == 1
    await asyncio.sleep(1.5)
    assert math.hypot(*server.autopilot.pose().velocity_ned_m_s[:2]) < 0.1
    assert server.autopilot.mode == server.autopilot.flavour.offboard_mode  # no autopilot failsafe needed


async def test_connect_times_out_with_what_to_check():
    port = free_udp_port()
    v = MavlinkVehicle(f"udpin://127.0.0.1:{port}", connect_timeout_s=1.0)
    t0 = time.monotonic()
    with pytest.raises(VehicleTimeout, match="heartbeat.*check"):
        await v.connect()
    assert time.monotonic() - t0 < 3.0
    await v.close()


async def test_close_while_flying_leaves_the_autopilot_holding(flight):
    server, v = flight
    await v.connect()
    await v.takeoff(1.0)
    await v.send_velocity(BodyVelocity(0.5))
    await asyncio.sleep(0.5)
    await v.close()
    ap = server.autopilot
    assert ap.mode == ap.flavour.hold_mode or ap.mode == "BRAKE"
    await asyncio.sleep(2.0)
    assert math.hypot(*server.autopilot.pose().velocity_ned_m_s[:2]) < 0.1 and ap.flying


COMPANION = """
import asyncio, sys
from vehicles.mavlink import MavlinkVehicle
from vehicles.base import BodyVelocity
async def main():
    v = MavlinkVehicle(sys.argv[1], connect_timeout_s=5)
    await v.connect()
    await v.takeoff(1.0)
    print("flying", flush=True)
    while True:
        await v.send_velocity(BodyVelocity(0.5, 0.0, 0.0, 0.0))
        await asyncio.sleep(0.033)
asyncio.run(main())
"""


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
async def test_killed_companion_leaves_the_vehicle_holding(autopilot):
    """SIGKILL mid-flight: the stream stops; PX4 holds after 1 s, ArduPilot stops after 3 s; no drift."""
    port = free_udp_port()
    async with AutopilotServer(autopilot, "paper-1", target=("127.0.0.1", port)) as server:
        ap = server.autopilot
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        proc = await asyncio.create_subprocess_exec(sys.executable, "-c", COMPANION, f"udpin://127.0.0.1:{port}",
                                                    stdout=subprocess.PIPE, env=env)
        try:
            line = await asyncio.wait_for(proc.stdout.readline(), 30)
            assert line.strip() == b"flying"
            await asyncio.sleep(1.0)
            assert math.hypot(*server.autopilot.pose().velocity_ned_m_s[:2]) > 0.3
        finally:
            proc.send_signal(signal.SIGKILL)
            await proc.wait()
        t_kill = ap.now()
        loss = ap.flavour.offboard_loss_s
        await asyncio.sleep(loss + 0.3)
        fs = [t for t, e in ap.events if "failsafe" in e]
        assert fs and fs[0] - ap.last_setpoint_s <= loss + 0.15 and fs[0] - t_kill <= loss + 0.15
        await asyncio.sleep(1.5)
        p0 = server.autopilot.pose().position_ned_m
        await asyncio.sleep(2.0)
        drift = math.dist(p0, server.autopilot.pose().position_ned_m)
        assert ap.flying and drift < 0.1, f"drifted {drift:.2f} m in 2 s after the failsafe"
        if autopilot == "px4":
            assert ap.mode == "AUTO_LOITER"


async def test_arming_waits_for_the_pre_arm_checks_within_ready_timeout():
    """A real autopilot denies arming until its EKF settles: takeoff retries within ready_timeout_s."""
    port = free_udp_port()
    async with AutopilotServer("ardupilot", "paper-1", target=("127.0.0.1", port), prearm_s=4.0) as server:
        async with MavlinkVehicle(f"udpin://127.0.0.1:{port}", connect_timeout_s=5, ready_timeout_s=1.5) as v:
            with pytest.raises(CommandRejected, match="arm: the autopilot refused"):
                await v.takeoff()                      # gives up after 1.5 s, the checks still failing
            assert not server.autopilot.armed
            v.ready_timeout_s = 20.0
            await v.takeoff()                          # retried until the checks pass at 4 s
            assert server.autopilot.now() >= 4.0 and v.telemetry().flying
            denials = [e for e in server.autopilot.summary()["events"] if "arming denied" in e[1]]
            assert len(denials) >= 2
            await v.land()
