"""Loopback helpers for the Tello tests: an emulator with a backend connected to it (and the free UDP ports,
:mod:`tests.ports`)."""

from __future__ import annotations

import contextlib
import errno

from tests.ports import free_udp_port  # noqa: F401  (the Tello tests import it from here)

EMULATOR_HOST = "127.0.0.2"


#: Tries with new ports when one picked by :func:`free_udp_port` was taken before the backend bound it.
_BIND_ATTEMPTS = 3


def _port_taken(exc: BaseException) -> bool:
    cause = exc.__cause__
    return isinstance(cause, OSError) and cause.errno == errno.EADDRINUSE


@contextlib.asynccontextmanager
async def emulated_tello(scenario="paper-1", *, video=True, faults=None, seed=0, sdk="2.0", **settings):
    """``(emulator, vehicle)``: a :class:`sitl.tello.TelloEmulator` on 127.0.0.2 and a connected
    :class:`vehicles.tello.TelloVehicle` talking to it over real UDP.

    The state and video ports are picked free and released before the backend binds them; another socket
    (the emulator's own, a test running beside) may take one in between (``EADDRINUSE``, seen once in CI),
    and then both start again on new ports."""
    from sitl.tello import TelloEmulator
    from vehicles.base import VehicleConnectionError
    from vehicles.tello import TelloSettings, TelloVehicle

    for attempt in range(_BIND_ATTEMPTS):
        state_port, video_port = free_udp_port(), free_udp_port()
        emu = TelloEmulator(scenario, host=EMULATOR_HOST, port=0, state_port=state_port, video_port=video_port,
                            video=video, faults=faults, seed=seed, sdk=sdk)
        await emu.start()
        try:
            vehicle = TelloVehicle(TelloSettings(host=EMULATOR_HOST, command_port=emu.bound_port,
                                                 state_port=state_port, video_port=video_port, video=video,
                                                 local_host="127.0.0.1", **settings))
            try:
                await vehicle.connect()  # on failure it has closed itself
            except VehicleConnectionError as exc:
                if attempt + 1 < _BIND_ATTEMPTS and _port_taken(exc):
                    continue
                raise
            async with vehicle:  # connected already: the exit lands it if flying and closes it
                yield emu, vehicle
            return
        finally:
            await emu.stop()
