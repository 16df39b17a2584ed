"""Loopback helpers for the Tello tests: free UDP ports and an emulator with a backend connected to it."""

from __future__ import annotations

import contextlib
import socket

EMULATOR_HOST = "127.0.0.2"


def free_udp_port(host: str = "127.0.0.1") -> int:
    with contextlib.closing(socket.socket(socket.AF_INET, socket.SOCK_DGRAM)) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


@contextlib.asynccontextmanager
async def emulated_tello(scenario="paper-1", *, video=True, faults=None, seed=0, sdk="2.0", **settings):
    """``(emulator, vehicle)``: a :class:`sitl.tello.TelloEmulator` on 127.0.0.2 and a connected
    :class:`vehicles.tello.TelloVehicle` talking to it over real UDP."""
    from sitl.tello import TelloEmulator
    from vehicles.tello import TelloSettings, TelloVehicle

    state_port, video_port = free_udp_port(), free_udp_port()
    emu = TelloEmulator(scenario, host=EMULATOR_HOST, port=0, state_port=state_port, video_port=video_port,
                        video=video, faults=faults, seed=seed, sdk=sdk)
    await emu.start()
    try:
        vehicle = TelloVehicle(TelloSettings(host=EMULATOR_HOST, command_port=emu.bound_port,
                                             state_port=state_port, video_port=video_port, video=video,
                                             local_host="127.0.0.1", **settings))
        async with vehicle:
            yield emu, vehicle
    finally:
        await emu.stop()
