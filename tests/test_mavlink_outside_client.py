"""Real MAVSDK as an outside client of the scripted autopilot: the calls of MAVSDK-Python's
``examples/offboard_velocity_body.py`` (speeds scaled to the room), on both flavours."""

from __future__ import annotations

import asyncio
import math
import time

import pytest
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.offboard import VelocityBodyYawspeed

from sitl.mavlink import AutopilotServer
from tests.mavlink_helpers import free_udp_port


async def _until(predicate, timeout_s: float) -> bool:
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if await predicate():
            return True
        await asyncio.sleep(0.1)
    return False


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
async def test_offboard_velocity_body_example(autopilot):
    port = free_udp_port()
    async with AutopilotServer(autopilot, "paper-1", target=("127.0.0.1", port)) as server:
        ap = server.autopilot
        drone = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        try:
            await drone.add_any_connection(f"udpin://127.0.0.1:{port}")
            system = await drone.first_autopilot(timeout_s=5.0)
            assert system is not None
            assert await _until(system.is_connected, 5.0)
            action, offboard, telemetry = ActionAsync(system), OffboardAsync(system), TelemetryAsync(system)
            if autopilot == "ardupilot":  # ArduPilot streams nothing until asked
                for name in ("position", "position_velocity_ned", "home", "health", "landed_state", "attitude_euler"):
                    await getattr(telemetry, f"set_rate_{name}")(10.0)
            # "Waiting for drone to have a global position estimate..."
            # and for a first attitude: until one arrives MAVSDK hands out NaN angles
            async def healthy():
                h = await telemetry.health()
                attitude = await telemetry.attitude_euler()
                return h.is_global_position_ok and h.is_home_position_ok and math.isfinite(attitude.yaw_deg)
            assert await _until(healthy, 8.0)
            await action.arm()
            if autopilot == "ardupilot":  # ArduCopter lifts off only on NAV_TAKEOFF (in GUIDED)
                await action.set_takeoff_altitude(1.0)
                await action.takeoff()
                await asyncio.sleep(3.0)
            await offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0))
            await offboard.start()
            # "Turn clock-wise and climb", "Turn back anti-clockwise", "Wait for a bit", "Fly a circle"
            yaw0 = (await telemetry.attitude_euler()).yaw_deg
            await offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, -0.2, 30.0))
            await asyncio.sleep(3.0)
            pv = await telemetry.position_velocity_ned()
            yaw1 = (await telemetry.attitude_euler()).yaw_deg
            assert pv.position.down_m < -0.3 and await telemetry.in_air()
            assert 30 < (yaw1 - yaw0) % 360 < 100
            await offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, -30.0))
            await asyncio.sleep(2.0)
            await offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0))
            await asyncio.sleep(1.0)
            p0 = (await telemetry.position_velocity_ned()).position
            await offboard.set_velocity_body(VelocityBodyYawspeed(0.4, 0.0, 0.0, 15.0))
            await asyncio.sleep(2.0)
            p1 = (await telemetry.position_velocity_ned()).position
            assert 0.5 < math.hypot(p1.north_m - p0.north_m, p1.east_m - p0.east_m) < 1.0
            assert ap.setpoint_stats(ap.now() - 4.0)["rate_hz"] >= 19
            await offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0))
            await asyncio.sleep(1.0)
            await offboard.stop()
            assert not await offboard.is_active()
            await action.land()

            async def landed():
                return not await telemetry.in_air()
            assert await _until(landed, 15.0)
            assert await _until(lambda: _not(telemetry.armed()), 5.0)
        finally:
            drone.destroy()
        assert server.runner.state().collisions == 0
        modes = [e for _, e in ap.events if e.startswith("mode")]
        assert any(ap.flavour.offboard_mode in m for m in modes) and any(ap.flavour.land_mode in m for m in modes)


async def _not(coro) -> bool:
    return not await coro
