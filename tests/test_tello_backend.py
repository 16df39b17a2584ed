"""Tello backend behaviours beyond the contract: video that stops, moves under the SDK's 20 cm, reads,
emergency, and the SDK 1.3 state format."""

from __future__ import annotations

import asyncio
import contextlib

import pytest

from companion.errors import ConfigError
from tests.tello_net import emulated_tello
from vehicles.base import CommandRejected, VehicleTimeout
from vehicles.tello import TelloSettings


async def test_frames_raise_vehicle_timeout_when_the_video_stops():
    async with emulated_tello("paper-1", frame_timeout_s=1.0) as (emu, v):
        async with contextlib.aclosing(v.frames()) as frames:
            first = await frames.__anext__()
            assert first.image.shape == (360, 480, 3)
            emu._sender.enabled = False  # the stream stops (as after a lost link)
            with pytest.raises(VehicleTimeout, match="no video frame"):
                for _ in range(200):
                    await frames.__anext__()


async def test_frames_are_stamped_at_exposure_not_arrival():
    async with emulated_tello("paper-1", video_latency_s=0.2) as (emu, v):
        async with contextlib.aclosing(v.frames()) as frames:
            f = await frames.__anext__()
            age_s = v.clock() - f.time_s         # arrival + decode + the 0.2 s the Tello cannot report
            assert 0.2 <= age_s < 0.2 + 0.5
    with pytest.raises(ConfigError, match="video_latency_s must be in 0..2 s"):
        TelloSettings(video_latency_s=-0.1)


async def test_small_moves_fly_by_rc_and_reads_use_the_drone_formats():
    async with emulated_tello("paper-1", video=False, sdk="1.3") as (emu, v):
        assert v.telemetry().battery_pct == 100.0          # SDK 1.3 state parsed
        assert await v.read("height?") == "0dm"
        with pytest.raises(CommandRejected, match="unknown command"):  # as SDK 1.3 firmware answers
            await v.read("sdk?")
        await v.takeoff()
        x0 = emu.runner.state().pose.position_ned_m[0]
        await v.move_relative(0.12, 0.0, 0.0, 0.3)         # under 20 cm: no SDK move exists
        x1 = emu.runner.state().pose.position_ned_m[0]
        assert 0.06 < x1 - x0 < 0.2
        assert emu.stats.motions == ["takeoff"]            # flown with rc, not a move command
        await v.emergency_stop()
        assert not v.telemetry().flying
        for _ in range(30):
            if not emu.runner.flying:
                break
            await asyncio.sleep(0.1)
        assert not emu.runner.flying and "emergency" in emu.stats.received
