"""The Tello backend on a bad link: 30 % loss plus reordering (and duplicates) on the command and state
ports; the flight completes or ends safely, and no motion reaches the drone twice.  Also the safety
paths: the dead-man, and cancellation in flight (rc 0 0 0 0, then land)."""

from __future__ import annotations

import asyncio
import math

from sitl.faults import FaultSpec
from tests.tello_net import emulated_tello
from vehicles.base import BodyVelocity, VehicleError

BAD = FaultSpec(loss=0.3, reorder=0.3, reorder_s=0.2, duplicate=0.1, delay_s=0.01, jitter_s=0.03)


async def test_lossy_reordered_link_flies_each_motion_once_and_lands():
    faults = {"command": BAD, "state": BAD}
    done = []
    async with emulated_tello("paper-1", faults=faults, seed=11) as (emu, v):
        try:
            await v.takeoff()
            done.append("takeoff")
            await v.move_relative(0.6, 0.0, 0.0, 0.4)
            done.append("move")
            await v.turn(math.radians(90), math.radians(60))
            done.append("turn")
            await v.move_relative(0.0, 0.3, -0.2, 0.4)
            done.append("go")
        except VehicleError as exc:  # allowed: ending safely is a pass, the checks below still apply
            done.append(f"failed: {exc}")
        await v.land()
        stats = v.stats()
        motions = list(emu.stats.motions)
        flying = emu.runner.flying
    print(f"\nunder faults: {done}; drone executed {motions}; backend {stats}")
    assert not flying, "the drone must end on the ground"
    assert motions[-1] == "land" and motions.count("takeoff") == 1
    moves = [m for m in motions if m not in ("takeoff", "land")]
    assert len(moves) == len(set(moves)), f"a motion reached the drone twice: {motions}"
    completed = [d for d in done if not d.startswith("failed")]
    # the flight completes, or ends safely: the steps that finished are in order, then a typed error
    assert completed == ["takeoff", "move", "turn", "go"][:len(completed)], done
    assert len(completed) == 4 or done[-1].startswith("failed: "), done
    assert stats["state_good"] > 0 and stats["stale_replies"] + stats["reply_timeouts"] > 0  # faults were real


async def test_land_is_sent_again_until_the_drone_starts_it():
    """Three ``land`` sends lost in a row (what a 30 % loss link does now and then) used to leave the drone
    hovering until its own 15 s auto-land; ``land`` has more tries than the other motions."""
    async with emulated_tello("paper-1", video=False) as (emu, v):
        await v.takeoff()
        incoming, lost = emu._incoming, []

        def lossy(data: bytes, addr) -> None:
            if data.strip() == b"land" and len(lost) < 3:
                lost.append(data)
                return
            incoming(data, addr)

        emu._incoming = lossy
        await v.land()
        assert len(lost) == 3
        assert emu.stats.motions == ["takeoff", "land"] and emu.stats.auto_lands == 0
        assert v.stats()["resent_lost_commands"] == 3
        assert not emu.runner.flying and not v.telemetry().flying


async def test_deadman_and_cancellation_end_in_rc_zero_then_land():
    async with emulated_tello("paper-1", video=False) as (emu, v):
        await v.takeoff()
        await v.send_velocity(BodyVelocity(0.3, 0.0, 0.0, 0.0))
        await asyncio.sleep(v.setpoint_timeout_s + 0.5)   # nobody feeds setpoints
        assert v.stats()["deadman_stops"] == 1
        rcs = [t for t in emu.stats.received if t.startswith("rc")]
        assert rcs[-1] == "rc 0 0 0 0" and "rc 0 30 0 0" in rcs

        async def mission():
            async with v:  # re-entering a connected vehicle: the exit path is what we test
                while True:
                    await v.send_velocity(BodyVelocity(0.2, 0.0, 0.0, 0.0))
                    await asyncio.sleep(0.05)

        task = asyncio.create_task(mission())
        await asyncio.sleep(0.5)
        task.cancel()
        try:
            await task
        except asyncio.CancelledError:
            pass
        received = list(emu.stats.received)
        i_land = len(received) - 1 - received[::-1].index("land")
        assert received[i_land - 1] == "rc 0 0 0 0", received[-5:]
        for _ in range(50):
            if not emu.runner.flying:
                break
            await asyncio.sleep(0.1)
        assert not emu.runner.flying
