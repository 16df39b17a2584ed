"""A scripted MAVLink autopilot (PX4 or ArduPilot flavour) that flies the SITL world, for MAVSDK to fly.

    python -m sitl.mavlink --autopilot px4 --scenario paper-1 --target 127.0.0.1:14540
    python -m sitl.mavlink --autopilot ardupilot --listen 127.0.0.1:14551     # MAVSDK udpout://127.0.0.1:14551

or in-process::

    async with AutopilotServer("px4", "paper-1", target=("127.0.0.1", port)) as ap:
        ...                      # ap.autopilot: the ScriptedAutopilot (events, setpoint_stats(), summary())

:mod:`sitl.mavlink.autopilot` holds the behaviour, :mod:`sitl.mavlink.flavours` the PX4/ArduPilot
differences, :mod:`sitl.mavlink.link` the UDP link (signing, fault injection), :mod:`sitl.mavlink.messages`
the telemetry encoding.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from pathlib import Path

from companion.errors import InvalidArgument
from sitl.mavlink.autopilot import ScriptedAutopilot
from sitl.mavlink.flavours import FLAVOURS, Flavour
from sitl.mavlink.link import Faults, MavLink

log = logging.getLogger(__name__)

__all__ = ["AutopilotServer", "Faults", "Flavour", "FLAVOURS", "MavLink", "ScriptedAutopilot"]

#: How often the run loop wakes to apply the rules and send what is due (s).
TICK_S = 0.005


class AutopilotServer:
    """The autopilot on its UDP link, the world paced to the wall clock by a WorldRunner, and a task that
    applies the autopilot's rules and streams telemetry."""

    def __init__(self, autopilot: str | Flavour = "px4", scenario="paper-1", *,
                 target: tuple[str, int] | None = None, listen: tuple[str, int] | None = None,
                 signing_key: bytes | None = None, faults: Faults | None = None, prearm_s: float = 0.0) -> None:
        from sitl.runner import WorldRunner
        from sitl.scenarios import Scenario, resolve
        from sitl.world import World

        flavour = FLAVOURS[autopilot] if isinstance(autopilot, str) else autopilot
        if not isinstance(scenario, Scenario):
            found = resolve(str(scenario))
            if len(found) != 1:
                raise InvalidArgument(f"scenario {scenario!r} names {len(found)} scenarios; pick one")
            scenario = found[0]
        self.scenario = scenario
        self.world = World(scenario, render=False)
        self.runner = WorldRunner(self.world)
        self.link = MavLink(lambda m: None, target=target, listen=listen, signing_key=signing_key, faults=faults)
        self.autopilot = ScriptedAutopilot(self.runner, flavour, self.link, prearm_s=prearm_s)
        self._task: asyncio.Task | None = None

    async def start(self) -> "AutopilotServer":
        await self.link.open()
        self.runner.start()  # paced to the wall clock, in its own thread
        self._task = asyncio.create_task(self._run(), name="sitl.mavlink")
        return self

    async def _run(self) -> None:
        ap = self.autopilot
        while True:
            ap.tick(ap.now())
            await asyncio.sleep(TICK_S)

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
            self._task = None
        self.link.close()
        self.runner.close()

    async def __aenter__(self) -> "AutopilotServer":
        return await self.start()

    async def __aexit__(self, *exc) -> None:
        await self.stop()


def load_key(path_or_hex: str) -> bytes:
    """A 32-byte signing key from a file (raw 32 bytes or 64 hex digits) or from 64 hex digits."""
    p = Path(path_or_hex)
    data = p.read_bytes() if p.exists() else path_or_hex.encode()
    if len(data) == 32:
        return data
    text = data.decode(errors="replace").strip()
    try:
        key = bytes.fromhex(text)
    except ValueError:
        key = b""
    if len(key) != 32:
        raise InvalidArgument("a signing key is 32 bytes: a file of 32 raw bytes or 64 hex digits")
    return key
