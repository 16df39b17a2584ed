"""The backends the contract suite runs against: one fixture, one param per backend.

Each param yields a :class:`Backend`: a connected vehicle plus the ground truth of the world it flies in
(the suite checks what the vehicle really did, not what it says).  To add a backend (the MAVLink one:
``open_vehicle("udpin://...")`` against ``python -m sitl.mavlink``), add its name to ``BACKENDS`` and a
branch in ``backend()`` that starts its emulator on loopback, connects the vehicle and yields
``Backend(vehicle, true_pose=...)``; every test below then runs on it unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import pytest

from sitl.world import TruePose
from vehicles.base import Vehicle

BACKENDS = ["sim", "tello", "mavlink-px4", "mavlink-ardupilot"]


@dataclass
class Backend:
    vehicle: Vehicle
    true_pose: Callable[[], TruePose]
    name: str


@pytest.fixture(params=BACKENDS)
async def backend(request):
    if request.param == "sim":
        from vehicles.sim import SimVehicle

        async with SimVehicle("paper-1") as v:
            yield Backend(v, v.true_pose, "sim")
    elif request.param == "tello":
        from tests.tello_net import emulated_tello

        async with emulated_tello("paper-1") as (emu, v):
            yield Backend(v, lambda: emu.runner.state().pose, "tello")
    elif request.param.startswith("mavlink-"):
        from sitl.mavlink import AutopilotServer
        from tests.mavlink_helpers import free_udp_port
        from vehicles.urls import open_vehicle

        port = free_udp_port()
        async with AutopilotServer(request.param.partition("-")[2], "paper-1", target=("127.0.0.1", port)) as ap:
            async with open_vehicle(f"udpin://127.0.0.1:{port}", camera="sim:paper-1") as v:
                yield Backend(v, ap.autopilot.pose, request.param)
    else:  # pragma: no cover
        raise AssertionError(request.param)
