"""The world runner: lockstep identical to stepping the world, paced to the wall clock, thread-safe access."""

from __future__ import annotations

import asyncio
import dataclasses
import math
import threading
import time

import pytest

from sitl.runner import ActionStatus, CommandError, LatestFrame, RunnerError, RunnerStopped, RunResult, WorldRunner
from sitl.scenarios import OdometryConfig, WindConfig, builtin
from sitl.world import World

CALM = dataclasses.replace(builtin("paper-1")[0], odometry=OdometryConfig(enabled=False),
                           wind=WindConfig(gust_std_m_s=0.0))
PAPER = builtin("paper-2")[0]  # wind and drifting odometry: the random streams are in use


def fly_direct(world: World) -> None:
    world.takeoff()
    world.run_until(lambda: world.autopilot.done, 15.0)
    world.move(0.4, -0.1, 0.05, 0.3)
    world.run_until(lambda: world.autopilot.done, 15.0)
    world.command_velocity(0.2, 0.1, 0.0, 0.3, timeout_s=0.5)
    world.run_for(1.0)  # the dead-man trips after 0.5 s


def fly_runner(runner: WorldRunner) -> None:
    for start in (runner.takeoff, lambda: runner.move(0.4, -0.1, 0.05, 0.3)):
        aid = start()
        assert runner.action_status(aid) is ActionStatus.RUNNING
        assert runner.run_until_sync(lambda: runner.action_status(aid) is not ActionStatus.RUNNING, 15.0)
        assert runner.action_status(aid) is ActionStatus.DONE
    runner.velocity(0.2, 0.1, 0.0, 0.3, timeout_s=0.5)
    t_end = runner.time_s + 1.0
    runner.run_until_sync(lambda: runner.time_s >= t_end - 1e-9, 2.0)


def test_lockstep_is_the_world_stepped_directly_bit_for_bit():
    a = World(PAPER, render=False)
    fly_direct(a)
    with WorldRunner(World(PAPER, render=False)) as r:
        fly_runner(r)
        b = r.world
        assert b.time_s == a.time_s
        assert b.data.qpos.tolist() == a.data.qpos.tolist()
        assert b.data.qvel.tolist() == a.data.qvel.tolist()
        assert b.odometry.position == a.odometry.position
        s = r.state()
        assert s.deadman_trips == a.autopilot.deadman_trips == 1
        assert s.mode.value == "hold" and s.flying and s.motors_on
        assert s.pose.position_ned_m == tuple(a.data.qpos[:3].tolist())
        assert 99.0 < s.battery_pct < 100.0
    a.close()


def test_state_listeners_see_the_state_every_period_and_change_nothing():
    a = World(PAPER, render=False)
    fly_direct(a)
    with WorldRunner(World(PAPER, render=False)) as r:
        with pytest.raises(CommandError):
            r.add_state_listener(lambda s: None, 0.0)
        seen, late = [], []
        r.add_state_listener(seen.append, 0.01)
        remove = r.add_state_listener(late.append, 0.05)
        fly_runner(r)
        n_late = len(late)
        remove()
        r.run_until_sync(lambda: False, 0.5)
        assert len(late) == n_late  # removed: not called again
        times = [s.time_s for s in seen]
        gaps = [b - a for a, b in zip(times, times[1:])]
        assert min(gaps) >= 0.01 - 1e-9 and max(gaps) < 0.01 + r.world.control_dt + 1e-9
        assert len(seen) == pytest.approx(times[-1] / 0.01, rel=0.2)
        assert seen[-1].time_s == pytest.approx(r.time_s, abs=0.011)
    # looking at the states moved nothing: the same flight bit for bit as the world stepped directly
    with WorldRunner(World(PAPER, render=False)) as r2:
        r2.add_state_listener(lambda s: None, 0.01)
        fly_runner(r2)
        assert r2.world.data.qpos.tolist() == a.data.qpos.tolist()
        assert r2.world.odometry.position == a.odometry.position
    a.close()


async def test_async_run_until_reports_why_it_stopped():
    with WorldRunner(World(dataclasses.replace(CALM, time_limit_s=1.0), render=False)) as r:
        aid = r.takeoff()
        res = await r.run_until(lambda: r.action_status(aid) is not ActionStatus.RUNNING, 15.0,
                                time_limit_s=1.0)
        assert res is RunResult.TIME_LIMIT and r.time_s == pytest.approx(1.0, abs=r.world.control_dt)
        assert await r.run_until(lambda: False, 0.1) is RunResult.TIMEOUT
        assert await r.run_until(lambda: r.action_status(aid) is not ActionStatus.RUNNING, 15.0) \
            is RunResult.DONE
        move = r.move(1.0, 0.0, 0.0, 0.3)
        r.hold()                                             # a newer command interrupts the motion
        assert r.action_status(move) is ActionStatus.INTERRUPTED
        assert await r.run_until(lambda: False, 1.0, interrupted=lambda: True) is RunResult.INTERRUPTED


def test_commands_are_checked_and_a_paced_runner_refuses_to_be_stepped():
    with WorldRunner(World(CALM, render=False)) as r:
        with pytest.raises(CommandError, match="forward_m"):
            r.move(math.nan, 0.0, 0.0, 0.3)
        with pytest.raises(CommandError, match="speed"):
            r.move(1.0, 0.0, 0.0, 0.0)
        with pytest.raises(CommandError, match="yaw_rate"):
            r.velocity(0.0, 0.0, 0.0, math.inf)
        with pytest.raises(RunnerError, match="lockstep"):
            asyncio.run(r.wait_action(1, 0.1))
        r.start()
        with pytest.raises(RunnerError, match="paced"):
            r.step()
    with pytest.raises(RunnerStopped, match="closed"):
        r.takeoff()


async def test_paced_runner_follows_the_wall_clock_and_reports_motion_ends():
    with WorldRunner(World(CALM, render=False)) as r:
        r.start()
        w0 = time.monotonic()
        aid = r.takeoff()                                    # from the asyncio thread
        assert await r.wait_action(aid, 0.05) is ActionStatus.RUNNING
        assert await r.wait_action(aid, 10.0) is ActionStatus.DONE
        took = time.monotonic() - w0
        s = r.state()
        assert s.flying and s.mode.value == "hold" and s.action_id == aid
        # The take-off climbs about 0.8 m at 0.6 m/s: it takes seconds of wall time, not milliseconds.
        assert took >= 0.9 * s.time_s and s.time_s > 1.0
        assert s.time_s <= r.wall_target_s() + 1e-6          # never ahead of the wall clock
        await asyncio.sleep(0.3)
        assert r.state().time_s >= s.time_s + 0.1            # time passes without anyone stepping
        assert r.state().specific_force_body_m_s2[2] == pytest.approx(-9.81, abs=1.0)
        # Setpoints from another thread; the dead-man holds after timeout_s of sim time.
        threading.Thread(target=r.velocity, args=(0.3, 0.0, 0.0, 0.0, 0.2)).start()
        await asyncio.sleep(0.6)
        s2 = r.state()
        assert s2.deadman_trips == 1 and s2.mode.value == "hold"
        aid = r.land()
        assert await r.wait_action(aid, 10.0) is ActionStatus.DONE
        assert not r.state().flying


async def test_paced_runner_delivers_newest_frames_and_survives_a_stall():
    with WorldRunner(World(CALM), max_catch_up_s=0.2) as r:
        slot = LatestFrame()
        seen: list[int] = []
        r.add_frame_listener(slot.put)
        remove = r.add_frame_listener(lambda f: seen.append(f.seq))
        r.streaming = True
        r.start()
        f1 = await slot.aget(2.0)
        assert f1 is not None and f1.image.shape == (360, 480, 3)
        assert f1.delivery_s - f1.time_s == pytest.approx(CALM.camera.latency_s, abs=1e-6)
        await asyncio.sleep(0.3)
        f2 = await slot.aget(2.0)
        assert f2 is not None and f2.seq > f1.seq + 3         # the ones in between were replaced
        assert slot.dropped >= 3
        remove()
        n = len(seen)
        await asyncio.sleep(0.1)
        assert len(seen) == n
        r.streaming = False
        with r._lock:                                          # a stalled stepping thread ...
            time.sleep(0.5)
            t_stalled = r.time_s
            w_released = time.monotonic()
        await asyncio.sleep(0.1)
        # ... catches up at most max_catch_up_s, then follows the wall clock again (to within the step
        # that was waiting on the lock and one control period of granularity: 2 * control_dt)
        assert r.time_s - t_stalled <= 0.2 + (time.monotonic() - w_released) + 2 * r.world.control_dt
        assert r.time_s - t_stalled >= 0.1
        assert r.state().lag_s < 0.25


async def test_a_failing_step_stops_the_runner_with_the_cause():
    r = WorldRunner(World(CALM, render=False))
    r.world.step = lambda: (_ for _ in ()).throw(FloatingPointError("physics diverged"))  # type: ignore
    aid = r.takeoff()
    r.start()
    assert await r.wait_action(aid, 2.0) is ActionStatus.INTERRUPTED
    with pytest.raises(RunnerStopped, match="physics diverged"):
        r.hold()
    r.close()
