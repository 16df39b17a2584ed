"""The emulator as a raw UDP client sees it: the SDK's replies, ranges, timing, state rate and auto-land."""

from __future__ import annotations

import asyncio
import socket
import time

import pytest

from sitl.tello import TelloEmulator
from tests.tello_net import EMULATOR_HOST, free_udp_port
from vehicles.tello.state import parse_state


class RawClient:
    """A bare SDK client: one UDP socket for commands, one for state, as a script on a laptop would."""

    def __init__(self, emu_port: int, state_port: int):
        self.addr = (EMULATOR_HOST, emu_port)
        self.cmd = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.cmd.bind(("127.0.0.1", 0))
        self.cmd.setblocking(False)
        self.state = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.state.bind(("127.0.0.1", state_port))
        self.state.setblocking(False)

    async def ask(self, text: str, timeout_s: float = 2.0) -> str | None:
        self.cmd.sendto(text.encode(), self.addr)
        return await self.reply(timeout_s)

    async def reply(self, timeout_s: float) -> str | None:
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            try:
                data, addr = self.cmd.recvfrom(2048)
                assert addr == self.addr  # replies come from the drone's command port
                return data.decode()
            except BlockingIOError:
                await asyncio.sleep(0.01)
        return None

    def states(self) -> list[tuple[bytes, tuple]]:
        out = []
        while True:
            try:
                out.append(self.state.recvfrom(2048))
            except BlockingIOError:
                return out

    def close(self) -> None:
        self.cmd.close()
        self.state.close()


@pytest.fixture
async def raw():
    state_port = free_udp_port()
    emu = TelloEmulator("paper-1", host=EMULATOR_HOST, port=0, state_port=state_port,
                        video_port=free_udp_port(), video=False, auto_land_s=2.0)
    await emu.start()
    client = RawClient(emu.bound_port, state_port)
    yield emu, client
    client.close()
    await emu.stop()


async def test_sdk_conversation(raw):
    emu, c = raw
    assert await c.ask("battery?", 0.3) is None          # silent until `command`
    assert await c.ask("command") == "ok"
    await asyncio.sleep(0.55)
    states = c.states()
    assert 4 <= len(states) <= 7                          # 10 Hz
    data, addr = states[-1]
    assert addr[0] == EMULATOR_HOST and parse_state(data).sdk == "2.0" and data.endswith(b";\r\n")
    assert await c.ask("battery?") == "100"
    assert await c.ask("height?") == "0dm"
    assert (await c.ask("tof?")).endswith("mm")
    assert await c.ask("sdk?") == "20"
    assert await c.ask("forward 50") == "error"            # on the ground
    assert await c.ask("fly away") == "unknown command: fly away"
    assert await c.ask("rc 0 0 0 0", 0.3) is None          # rc: no reply
    t0 = time.monotonic()
    assert await c.ask("takeoff", 10.0) == "ok"
    took = time.monotonic() - t0
    assert 0.5 < took < 8.0                               # the reply comes when the motion ends
    assert await c.ask("forward 10") == "out of range"
    assert await c.ask("go 10 10 10 20") == "out of range"  # all within +-20 cm
    assert await c.ask("cw 400") == "out of range"
    assert await c.ask("speed 50") == "ok"
    c.cmd.sendto(b"forward 50", c.addr)
    await asyncio.sleep(0.2)
    assert await c.ask("cw 90", 0.5) == "error Not joystick"  # one motion at a time
    t0 = time.monotonic()
    assert await c.reply(8.0) == "ok"                         # the forward 50 ends ...
    assert time.monotonic() - t0 > 0.4                        # ... after flying 50 cm at 50 cm/s
    assert emu.stats.motions == ["takeoff", "forward 50"]
    assert await c.ask("land", 10.0) == "ok"
    assert not emu.runner.flying


async def test_auto_land_without_commands(raw):
    emu, c = raw
    assert await c.ask("command") == "ok"
    assert await c.ask("takeoff", 10.0) == "ok"
    for _ in range(3):                        # commands keep it up ...
        await asyncio.sleep(1.0)
        c.cmd.sendto(b"rc 0 0 0 0", c.addr)
    assert emu.runner.flying and emu.stats.auto_lands == 0
    await asyncio.sleep(2.6)                  # ... silence lands it (auto_land_s = 2 here; 15 s by default)
    assert emu.stats.auto_lands == 1
    for _ in range(60):
        if not emu.runner.flying:
            break
        await asyncio.sleep(0.1)
    assert not emu.runner.flying
