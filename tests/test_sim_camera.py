"""The ``sim`` camera over an outside autopilot: the vehicle's pose at opening is the scenario's start."""

from __future__ import annotations

import math

import pytest

from vehicles.base import Telemetry
from vehicles.cameras.sim import SimCamera


class _Parked:
    """A vehicle standing where an earlier flight left it: 1.2 m north, 0.4 m west of the autopilot's
    origin, 3 cm below it, facing south."""

    def __init__(self) -> None:
        self.tel = Telemetry(0.0, position_ned_m=(1.2, -0.4, 0.03), yaw_rad=math.pi)

    def telemetry(self) -> Telemetry:
        return self.tel

    def clock(self) -> float:
        return 0.0


async def test_a_second_flight_starts_at_the_scenarios_start_wherever_the_first_one_landed():
    cam = SimCamera("paper-1")
    v = _Parked()
    await cam.open(v)
    try:
        st = cam.scenario.start
        c, s = math.cos(st.yaw_rad), math.sin(st.yaw_rad)
        # where it stands: under the scenario's start, facing as the scenario faces
        (n0, e0, d0), yaw = cam.world_pose(v.tel)
        assert (n0, e0) == pytest.approx(st.position_ned_m[:2], abs=1e-9)
        assert math.remainder(yaw - st.yaw_rad, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
        # 1 m forward (south for the autopilot) and 0.5 m up: 1 m along the scenario's heading, 0.5 m up
        p, _ = cam.world_pose(Telemetry(0.0, position_ned_m=(0.2, -0.4, -0.47), yaw_rad=math.pi))
        assert p == pytest.approx((n0 + c, e0 + s, d0 - 0.5), abs=1e-9)
        # turned 90 deg right: 90 deg right of the scenario's heading
        _, yaw = cam.world_pose(Telemetry(0.0, position_ned_m=(1.2, -0.4, 0.03), yaw_rad=-math.pi / 2))
        assert math.remainder(yaw - st.yaw_rad - math.pi / 2, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
    finally:
        await cam.close()
