"""Shared pieces of the MAVLink tests: free loopback ports, a pymavlink ground-station client and
``companion fly`` in a process of its own."""

from __future__ import annotations

import asyncio
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from tests.ports import free_udp_port  # noqa: E402,F401  (the MAVLink tests import it from here)

ROOT = Path(__file__).resolve().parents[1]


async def companion_fly(*args: str, timeout_s: float) -> tuple[int, bytes, bytes]:
    """``python -m companion fly ARGS`` from this checkout (rendering headless unless told), killed after
    ``timeout_s`` (the time-out raised): its return code, standard output and standard error."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    proc = await asyncio.create_subprocess_exec(sys.executable, "-m", "companion", "fly", *args,
                                                stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE,
                                                env=env)
    try:
        out, err = await asyncio.wait_for(proc.communicate(), timeout_s)
    finally:
        if proc.returncode is None:
            proc.kill()
            await proc.wait()
    return proc.returncode, out, err


class Client:
    """A pymavlink ground station (sysid 255, compid 190) listening on a loopback port.

    Blocking pymavlink calls run in a thread so the autopilot on the test's event loop keeps running.
    """

    def __init__(self, port: int, signing_key: bytes | None = None) -> None:
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255,
                                               source_component=190, dialect="common")
        if signing_key is not None:
            self.conn.setup_signing(signing_key, sign_outgoing=True)

    async def recv(self, kind: str | list[str], timeout_s: float = 3.0, condition=None):
        """The next message of ``kind`` (and ``condition``) within ``timeout_s``, else None."""
        kinds = {kind} if isinstance(kind, str) else set(kind)
        t_end = time.monotonic() + timeout_s

        def scan():  # read what has arrived (mavutil's recv_match stalls on a backlog here)
            while True:
                msg = self.conn.recv_msg()
                if msg is None:
                    return None
                if msg.get_type() in kinds and (condition is None or condition(msg)):
                    return msg

        while time.monotonic() < t_end:
            msg = await asyncio.to_thread(scan)
            if msg is not None:
                return msg
            await asyncio.sleep(0.01)
        return None

    async def heartbeat(self, timeout_s: float = 3.0):
        return await self.recv("HEARTBEAT", timeout_s)

    def command(self, cmd: int, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(1, 1, cmd, 0, *p)

    async def ack(self, cmd: int, *params: float, timeout_s: float = 2.0) -> int | None:
        """Send COMMAND_LONG and wait for its ACK, re-sending every 0.5 s as MAVSDK does (UDP may drop)."""
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            self.command(cmd, *params)
            msg = await self.recv("COMMAND_ACK", min(0.5, t_end - time.monotonic()), lambda m: m.command == cmd)
            if msg is not None:
                return msg.result
        return None

    def velocity_body(self, forward: float, right: float = 0.0, down: float = 0.0, yaw_rate: float = 0.0) -> None:
        self.conn.mav.set_position_target_local_ned_send(0, 1, 1, mavlink.MAV_FRAME_BODY_NED, 0x05C7, 0, 0, 0,
                                                         forward, right, down, 0, 0, 0, 0, yaw_rate)

    def close(self) -> None:
        self.conn.close()
