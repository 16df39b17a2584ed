"""PX4 OFFBOARD and ArduPilot GUIDED, as the backend sees them: every difference in one place.

=====================  ==============================  =====================================
                       PX4                             ArduPilot (ArduCopter)
=====================  ==============================  =====================================
offboard mode          OFFBOARD (needs a setpoint      GUIDED (MAVSDK calls it Offboard);
                       stream first; MAVSDK sends it)  setpoints ignored in other modes
setpoint loss          > COM_OF_LOSS_T (1 s): leaves   > GUID_TIMEOUT (3 s): stops, stays
                       OFFBOARD for Hold/Position      in GUIDED
take-off height        MIS_TAKEOFF_ALT (PARAM_SET)     NAV_TAKEOFF param7 (MAVSDK keeps it)
telemetry by default   streams everything              HEARTBEAT only: rates must be asked
hold                   AUTO_LOITER                     LOITER / BRAKE
arming                 in the mode it is in            not in LAND or BRAKE (where a landing
                                                       leaves it): GUIDED first
=====================  ==============================  =====================================

:func:`profile_for` picks the profile from the autopilot MAVSDK reports in the HEARTBEAT.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class AutopilotProfile:
    name: str
    #: Seconds without a setpoint after which the autopilot's own failsafe acts.
    setpoint_loss_s: float
    #: Whether that failsafe leaves the offboard mode (the companion must not resume without asking).
    loss_leaves_offboard: bool
    #: Telemetry rates (Hz) to request: ``TelemetryAsync.set_rate_<name>``.
    rates_hz: tuple[tuple[str, float], ...]
    #: Rates a failure to set is worth a warning for (the rest are nice to have).
    required_rates: frozenset[str]
    #: Wait at most this long for the take-off to reach its height (s), per metre of height plus 8 s.
    takeoff_s_per_m: float = 4.0
    #: The mode to arm in, as ``MAV_CMD_DO_SET_MODE``'s (base mode, custom mode), set first when the
    #: autopilot is in another (MAVSDK names ArduPilot's GUIDED "OFFBOARD"); None: arm in the mode it is in.
    #: ArduCopter refuses to arm in LAND and BRAKE, where a flight leaves it, so a second take-off failed
    #: until the autopilot was rebooted.
    arm_mode: tuple[float, float] | None = None


_RATES = (("position_velocity_ned", 50.0), ("attitude_euler", 50.0), ("landed_state", 5.0),
          ("in_air", 5.0), ("battery", 1.0), ("distance_sensor", 10.0), ("home", 0.5))

PX4 = AutopilotProfile("px4", setpoint_loss_s=1.0, loss_leaves_offboard=True, rates_hz=_RATES,
                       required_rates=frozenset())
ARDUPILOT = AutopilotProfile("ardupilot", setpoint_loss_s=3.0, loss_leaves_offboard=False, rates_hz=_RATES,
                             required_rates=frozenset({"position_velocity_ned", "attitude_euler",
                                                       "landed_state"}),
                             arm_mode=(1.0, 4.0))  # MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, COPTER_MODE_GUIDED
GENERIC = AutopilotProfile("generic", setpoint_loss_s=1.0, loss_leaves_offboard=True, rates_hz=_RATES,
                           required_rates=frozenset({"position_velocity_ned", "attitude_euler"}))


def profile_for(autopilot_name: str) -> AutopilotProfile:
    """The profile for MAVSDK's ``Autopilot`` name (``PX4``, ``ARDUPILOT``, anything else: generic)."""
    key = autopilot_name.upper()
    if key.endswith("PX4"):
        return PX4
    if key.endswith("ARDUPILOT"):
        return ARDUPILOT
    return GENERIC
