"""The embedded SITL vehicle through the async Vehicle interface."""

from __future__ import annotations

import asyncio
import dataclasses
import math
import time

import numpy as np
import pytest

from companion.errors import ConfigError
from sitl.scenarios import OdometryConfig, WindConfig, builtin
from vehicles.base import (
    HOVER,
    BodyVelocity,
    CommandRejected,
    NotFlying,
    Vehicle,
    VehicleConnectionError,
    VehicleTimeout,
)
from vehicles.sim import SimVehicle

CALM = dataclasses.replace(builtin("paper-1")[0], odometry=OdometryConfig(enabled=False),
                           wind=WindConfig(gust_std_m_s=0.0))


async def take(vehicle: Vehicle, n: int, command: BodyVelocity | None = None) -> list:
    out = []
    async for f in vehicle.frames():
        out.append((f, vehicle.clock()))
        if command is not None:
            await vehicle.send_velocity(command)
        if len(out) >= n:
            break
    return out


async def test_lifecycle_and_errors_on_the_ground():
    with pytest.raises(ConfigError, match="6 scenarios"):
        SimVehicle("paper")
    v = SimVehicle("paper-1")
    assert isinstance(v, Vehicle) and v.name == "sim paper-1"
    assert v.camera == builtin("paper-1")[0].camera.model
    with pytest.raises(VehicleConnectionError, match="connect"):
        await v.takeoff()
    async with v:
        t = v.telemetry()
        assert not t.flying and t.time_s == 0.0 and t.height_m == pytest.approx(0.025, abs=0.01)
        with pytest.raises(NotFlying):
            await v.send_velocity(BodyVelocity(0.2))
        with pytest.raises(NotFlying):
            await v.move_relative(1.0, 0.0, 0.0, 0.3)
        with pytest.raises(NotFlying):
            await v.turn(1.0, 0.5)
        await v.hold()          # no-ops on the ground
        await v.land()
        assert v.clock() == 0.0
    assert v.world.closed and v.world.camera.renderer is None
    with pytest.raises(VehicleConnectionError):
        await v.connect()
    with pytest.raises(VehicleConnectionError):
        v_frames = v.frames()
        await v_frames.__anext__()
    await v.close()  # twice is fine


async def test_takeoff_velocity_frames_land():
    async with SimVehicle(CALM) as v:
        await v.takeoff()
        t = v.telemetry()
        assert t.flying and 1.0 < t.time_s < 4.0
        assert v.true_pose().position_ned_m[2] == pytest.approx(-0.4, abs=0.04)
        assert t.height_m == pytest.approx(0.4, abs=0.04)
        with pytest.raises(CommandRejected):
            await v.takeoff()
        x0 = v.true_pose().position_ned_m[0]
        frames = await take(v, 60, BodyVelocity(0.3, 0.0, 0.0, 0.0))
        lat = CALM.camera.latency_s
        dt = CALM.physics.timestep_s
        period = 1.0 / CALM.camera.fps
        for f, received in frames:
            assert f.image.shape == (360, 480, 3) and f.image.dtype == np.uint8
            assert received - f.time_s == pytest.approx(lat, abs=dt + 1e-9)   # frames arrive latency-late
        times = np.array([f.time_s for f, _ in frames])
        assert np.allclose(np.diff(times), period, atol=dt)
        seqs = [f.seq for f, _ in frames]
        assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))
        # 60 frames at 30 fps = 2 s of 0.3 m/s (minus the 0.4 s response)
        assert v.true_pose().position_ned_m[0] - x0 == pytest.approx(0.3 * 2.0 - 0.3 * 0.4, abs=0.08)
        view = v.entrance_view()
        assert view.side == "outside" and view.in_image
        await v.land()
        assert not v.telemetry().flying
        assert v.true_pose().position_ned_m[2] == pytest.approx(-0.025, abs=0.005)


async def test_dead_man_holds_the_vehicle():
    async with SimVehicle(CALM, setpoint_timeout_s=0.5) as v:
        await v.takeoff()
        p0 = np.array(v.true_pose().position_ned_m)
        await v.send_velocity(BodyVelocity(0.4, 0.0, 0.0, 0.0))
        t_sent = v.clock()
        await take(v, 75)                     # 2.5 s without a new setpoint
        assert v.world.autopilot.deadman_trips == 1
        speed = np.linalg.norm(v.true_pose().velocity_ned_m_s)
        moved = np.linalg.norm(np.array(v.true_pose().position_ned_m) - p0)
        assert speed < 0.03
        assert 0.05 < moved < 0.4 * 0.5 + 0.15   # about 0.5 s of flight, then braked
        assert v.clock() - t_sent > 2.0
        await v.send_velocity(HOVER)
        assert v.world.autopilot.mode.value == "velocity"


async def test_move_turn_by_odometry_and_telemetry():
    async with SimVehicle(builtin("paper-1")[0]) as v:   # default drifting odometry
        await v.takeoff()
        t0 = v.telemetry()
        p0 = np.array(v.true_pose().position_ned_m)
        await v.move_relative(1.0, 0.3, -0.1, 0.3)
        t1 = v.telemetry()
        moved_odo = np.array(t1.position_ned_m) - np.array(t0.position_ned_m)
        assert np.linalg.norm(moved_odo - [1.0, 0.3, -0.1]) < 0.035
        moved_true = np.array(v.true_pose().position_ned_m) - p0
        assert np.linalg.norm(moved_true - [1.0, 0.3, -0.1]) < 0.15
        await v.turn(math.radians(90), math.radians(60))
        assert math.degrees(v.telemetry().yaw_rad - t1.yaw_rad) == pytest.approx(90, abs=1.5)
        with pytest.raises(CommandRejected):
            await v.move_relative(1.0, 0, 0, 5.0)       # faster than the vehicle can fly
        with pytest.raises(CommandRejected):
            await v.turn(1.0, 0.0)
        t = v.telemetry()
        assert 0 < t.battery_pct < 100 and t.flying


async def test_frames_keep_flowing_while_another_task_moves():
    async with SimVehicle(CALM) as v:
        await v.takeoff()
        got = []

        async def consume():
            async for f in v.frames():
                got.append((f.time_s, v.clock()))

        task = asyncio.create_task(consume())
        await asyncio.sleep(0)
        t0 = v.clock()
        await v.move_relative(0.6, 0.0, 0.0, 0.3)
        t1 = v.clock()
        await asyncio.sleep(0)
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task
        during = [t for t, _ in got if t0 <= t <= t1]
        assert len(during) >= 0.6 * (t1 - t0) * CALM.camera.fps
        assert not v.world.streaming   # the iterator closed: rendering stops


async def test_same_scenario_same_frames_and_trajectory():
    async def run():
        async with SimVehicle(builtin("paper-3")[0]) as v:
            await v.takeoff()
            frames = await take(v, 20, BodyVelocity(0.2, -0.1, 0.0, 0.1))
            return [f.image for f, _ in frames], v.true_pose(), v.telemetry()

    a, b = await run(), await run()
    assert all(np.array_equal(x, y) for x, y in zip(a[0], b[0]))
    assert a[1] == b[1] and a[2] == b[2]


async def test_emergency_stop_cuts_the_motors():
    async with SimVehicle(CALM) as v:
        await v.takeoff()
        await v.emergency_stop()
        assert not v.telemetry().flying
        await take(v, 40)
        assert v.true_pose().position_ned_m[2] == pytest.approx(-0.025, abs=0.01)
        with pytest.raises(NotFlying):
            await v.send_velocity(HOVER)


async def test_time_limit_and_realtime_pacing():
    sc = dataclasses.replace(CALM, time_limit_s=2.5)
    async with SimVehicle(sc) as v:
        await v.takeoff()
        with pytest.raises(VehicleTimeout, match="time limit"):
            await take(v, 1000)
        await v.land()                      # landing still works past the limit
        assert not v.telemetry().flying
    async with SimVehicle(CALM, realtime=True) as v:
        t0 = time.monotonic()
        await take(v, 9)                    # 9 frames + latency = 0.4 s of sim time
        wall, sim = time.monotonic() - t0, v.clock()
        assert sim > 0.35 and wall >= 0.9 * sim
        last_seq = (await take(v, 1))[0][0].seq
        await asyncio.sleep(0.3)            # the caller is busy: the vehicle's time passes too
        (f, received), = await take(v, 1)   # the newest frame: the ones exposed meanwhile are skipped
        # Sim time follows the wall clock (never ahead of it; behind only as far as a loaded machine lags).
        assert time.monotonic() - t0 - 0.4 <= received <= time.monotonic() - t0 + 0.01
        assert CALM.camera.latency_s - 1e-9 <= received - f.time_s <= CALM.camera.latency_s + 1 / 30 + 0.003
        assert f.seq - last_seq >= 7


async def test_frames_can_be_cancelled():
    async with SimVehicle(CALM) as v:
        await v.takeoff()

        async def forever():
            async for _ in v.frames():
                pass

        with pytest.raises(asyncio.TimeoutError):
            await asyncio.wait_for(forever(), timeout=0.3)
        assert v.clock() > 1.0


async def test_dropped_frames_and_latency_jitter():
    from sitl.scenarios import CameraConfig

    sc = dataclasses.replace(CALM, camera=CameraConfig(drop_prob=0.3, latency_jitter_s=0.05))
    async with SimVehicle(sc) as v:
        await v.takeoff()
        frames = await take(v, 40)
    seqs = np.array([f.seq for f, _ in frames])
    assert (np.diff(seqs) > 1).any() and (np.diff(seqs) >= 1).all()
    kept = len(seqs) / (seqs[-1] - seqs[0] + 1)
    assert 0.5 < kept < 0.9
    lat = np.array([r - f.time_s for f, r in frames])
    dt = CALM.physics.timestep_s
    assert lat.min() >= 0.12 - 1e-9 and lat.max() <= 0.12 + 0.05 + 1.0 / 30 + dt
    assert lat.std() > 0.005
    assert np.all(np.diff([f.time_s for f, _ in frames]) > 0)


async def test_truth_through_the_vehicle():
    async with SimVehicle(CALM) as v:
        t = v.truth
        assert t is v.world.truth and t.collisions == [] and not t.inside_box and not t.passed_through
        assert t.min_clearance_m > 2.0           # far from the box at the start
        await v.takeoff()
        await v.move_relative(-0.2, 0.0, 0.0, 0.3)
        assert len(v.world.trace) > 10 and v.world.trace[-1][0] <= v.clock()


async def test_a_busy_consumer_gets_the_newest_frame():
    async with SimVehicle(CALM) as v:
        await v.takeoff()
        frames = v.frames()
        first = await frames.__anext__()
        await v.move_relative(0.3, 0.0, 0.0, 0.3)       # ~2 s during which the consumer does not pull
        nxt = await frames.__anext__()
        assert nxt.seq - first.seq > 30                  # the frames exposed during the move were skipped
        assert v.clock() - nxt.time_s == pytest.approx(CALM.camera.latency_s, abs=1 / 30 + 0.003)
        await frames.aclose()
        assert not v.world.streaming


async def test_no_frames_for_seconds_is_a_timeout():
    from sitl.scenarios import CameraConfig

    sc = dataclasses.replace(CALM, camera=CameraConfig(drop_prob=0.9999))
    async with SimVehicle(sc) as v:
        with pytest.raises(VehicleTimeout, match="no frame"):
            await take(v, 5)


async def test_long_latency_frames_still_arrive():
    from sitl.scenarios import CameraConfig

    sc = dataclasses.replace(CALM, camera=CameraConfig(latency_s=0.9))   # 27 frames in flight at 30 fps
    async with SimVehicle(sc, frame_buffer=4) as v:
        frames = await take(v, 5)
    for f, received in frames:
        assert received - f.time_s == pytest.approx(0.9, abs=0.003)
    assert [f.seq for f, _ in frames] == list(range(frames[0][0].seq, frames[0][0].seq + 5))


async def test_a_newer_command_interrupts_a_running_move():
    async with SimVehicle(CALM, render=False) as v:
        await v.takeoff()
        move = asyncio.create_task(v.move_relative(1.0, 0.0, 0.0, 0.3))
        await asyncio.sleep(0)              # the move starts stepping
        await asyncio.sleep(0)
        await v.hold()
        with pytest.raises(CommandRejected, match="interrupted"):
            await move
        assert v.clock() < 3.0 and v.telemetry().flying
