"""The Vehicle contract, one set of tests for every backend (see conftest.py for the backends).

Time passes through the vehicle's own camera (:func:`watch`), so the same test runs in lockstep
simulation and on a vehicle paced to the wall clock.
"""

from __future__ import annotations

import contextlib
import math

import pytest

from vehicles.base import BodyVelocity, CommandRejected, NotFlying


async def watch(vehicle, seconds: float, command: BodyVelocity | None = None) -> int:
    """Let ``seconds`` pass on the vehicle clock while pulling frames (sending ``command`` each frame)."""
    t0 = vehicle.clock()
    n = 0
    async with contextlib.aclosing(vehicle.frames()) as frames:
        async for _ in frames:
            n += 1
            if command is not None:
                await vehicle.send_velocity(command)
            if vehicle.clock() - t0 >= seconds:
                break
    return n


def speed(pose) -> float:
    return math.sqrt(sum(v * v for v in pose.velocity_ned_m_s))


async def test_on_the_ground_telemetry_and_refusals(backend):
    v = backend.vehicle
    tel = v.telemetry()
    assert tel.flying is False and abs(tel.time_s - v.clock()) < 2.0
    assert tel.battery_pct is not None and 50 <= tel.battery_pct <= 100
    with pytest.raises(NotFlying):
        await v.send_velocity(BodyVelocity(0.2, 0, 0, 0))
    with pytest.raises(NotFlying):
        await v.move_relative(0.5, 0, 0, 0.3)
    await v.land()  # on the ground: nothing to do
    await v.hold()


async def test_frames_are_bgr_at_the_camera_size_on_the_vehicle_clock(backend):
    v = backend.vehicle
    cam = v.camera
    seqs = []
    async with contextlib.aclosing(v.frames()) as frames:
        async for f in frames:
            assert f.image.shape == (cam.height, cam.width, 3) and f.image.dtype.name == "uint8"
            assert f.time_s <= v.clock() + 1e-6 and v.clock() - f.time_s < 1.0
            seqs.append(f.seq)
            if len(seqs) == 5:
                break
    assert seqs == sorted(seqs) and len(set(seqs)) == 5


async def test_a_flight_takeoff_velocity_deadman_move_turn_land(backend):
    v = backend.vehicle
    await v.takeoff()
    p = backend.true_pose()
    assert v.telemetry().flying and -p.position_ned_m[2] > 0.2
    with pytest.raises(CommandRejected):
        await v.takeoff()
    # velocity: forward at 0.3 m/s for 1.5 s moves the vehicle forward, not sideways
    x0, y0 = p.position_ned_m[:2]
    await watch(v, 1.5, BodyVelocity(0.3, 0.0, 0.0, 0.0))
    p = backend.true_pose()
    assert 0.15 < p.position_ned_m[0] - x0 < 0.7 and abs(p.position_ned_m[1] - y0) < 0.1
    # dead-man: no more setpoints and the vehicle comes to rest by itself
    await watch(v, v.setpoint_timeout_s + 2.0)
    assert speed(backend.true_pose()) < 0.08
    # move by odometry: within 10 cm of 0.5 m forward
    p0 = backend.true_pose().position_ned_m
    await v.move_relative(0.5, 0.0, 0.0, 0.4)
    p1 = backend.true_pose().position_ned_m
    assert abs((p1[0] - p0[0]) - 0.5) < 0.1 and abs(p1[1] - p0[1]) < 0.1
    # turn: a quarter turn clockwise, within 6 degrees
    yaw0 = backend.true_pose().yaw_rad
    await v.turn(math.pi / 2, math.radians(60))
    dyaw = math.degrees((backend.true_pose().yaw_rad - yaw0 + math.pi) % (2 * math.pi) - math.pi)
    assert abs(dyaw - 90.0) < 6.0
    await v.land()
    assert not v.telemetry().flying and -backend.true_pose().position_ned_m[2] < 0.1


async def test_telemetry_history_holds_the_attitude_between_frames(backend):
    """The rows of the last second as they arrived: newer than asked, in time order, at 8 Hz or more (a
    Tello's state at 10 Hz, an autopilot's attitude stream, the simulator's 100 Hz), the newest current,
    and with the attitude the vehicle had: the nose down while it speeds up forward."""
    v = backend.vehicle
    await v.takeoff()
    await watch(v, 1.0)
    t0 = v.clock()
    await watch(v, 0.8, BodyVelocity(0.4, 0.0, 0.0, 0.0))
    rows = v.telemetry_history(t0)
    times = [r.time_s for r in rows]
    assert times == sorted(times) and len(set(times)) == len(times) and all(t > t0 for t in times)
    span = times[-1] - times[0]
    assert span > 0.5 and (len(rows) - 1) / span >= 8.0
    assert v.clock() - times[-1] < 0.3
    assert min(r.pitch_rad for r in rows) < math.radians(-1.0) and all(r.flying for r in rows)
    assert v.telemetry_history(times[-1]) == ()
    await v.land()


async def test_close_is_safe_twice_and_refuses_later_use(backend):
    v = backend.vehicle
    await v.close()
    await v.close()
    with pytest.raises(Exception) as err:
        await v.takeoff()
    assert "connect" in str(err.value) or "closed" in str(err.value)
