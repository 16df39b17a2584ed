"""What differs between the PX4 and the ArduPilot (ArduCopter) flavour of the scripted autopilot.

Mode names are the autopilot's own; :class:`Flavour` encodes them into HEARTBEAT ``custom_mode`` the way
the real firmware does (PX4: ``main_mode << 16 | sub_mode << 24``; ArduCopter: the mode number), decodes
``MAV_CMD_DO_SET_MODE`` parameters back into them, and holds the offboard rules:

* PX4 OFFBOARD is entered only while setpoints have streamed within ``offboard_loss_s`` (``COM_OF_LOSS_T``,
  1 s); when they stop for longer the vehicle fails over to HOLD (AUTO_LOITER); setpoints are accepted as
  proof of life in any mode but act only in OFFBOARD.
* ArduCopter acts on setpoints only in GUIDED, ignores them elsewhere, and after ``GUID_TIMEOUT`` (3 s)
  without one zeroes the velocity and holds while staying in GUIDED.  It streams nothing but HEARTBEAT
  until asked (``SET_MESSAGE_INTERVAL``), as a real ArduPilot with ``SRx_*`` at zero does.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink

#: PX4 (main_mode, sub_mode) per mode name (px4_custom_mode.h).
PX4_MODES: dict[str, tuple[int, int]] = {
    "MANUAL": (1, 0), "ALTCTL": (2, 0), "POSCTL": (3, 0), "AUTO_READY": (4, 1), "AUTO_TAKEOFF": (4, 2),
    "AUTO_LOITER": (4, 3), "AUTO_MISSION": (4, 4), "AUTO_RTL": (4, 5), "AUTO_LAND": (4, 6), "ACRO": (5, 0),
    "OFFBOARD": (6, 0), "STABILIZED": (7, 0),
}
#: ArduCopter mode numbers (ArduCopter/mode.h).
APM_MODES: dict[str, int] = {
    "STABILIZE": 0, "ACRO": 1, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6, "CIRCLE": 7,
    "LAND": 9, "POSHOLD": 16, "BRAKE": 17, "SMART_RTL": 21,
}

#: Messages the autopilot can stream (id -> name).
STREAMABLE: dict[int, str] = {
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: "SYS_STATUS",
    mavlink.MAVLINK_MSG_ID_ATTITUDE: "ATTITUDE",
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: "ATTITUDE_QUATERNION",
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: "LOCAL_POSITION_NED",
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: "GLOBAL_POSITION_INT",
    mavlink.MAVLINK_MSG_ID_ODOMETRY: "ODOMETRY",
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: "EXTENDED_SYS_STATE",
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: "BATTERY_STATUS",
    mavlink.MAVLINK_MSG_ID_DISTANCE_SENSOR: "DISTANCE_SENSOR",
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: "HOME_POSITION",
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: "GPS_RAW_INT",
    mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT: "EKF_STATUS_REPORT",  # ArduPilot's; MAVSDK's health reads it
}


@dataclass(frozen=True)
class Flavour:
    name: str
    autopilot: int                      # MAV_AUTOPILOT_*
    boot_mode: str
    hold_mode: str                      # where takeoff ends and failsafes go
    offboard_mode: str                  # the mode velocity setpoints act in
    takeoff_mode: str
    land_mode: str
    offboard_loss_s: float              # PX4: leave OFFBOARD; ArduPilot: stop, stay GUIDED
    leaves_offboard_on_loss: bool
    offboard_needs_stream: bool         # PX4 refuses OFFBOARD without a recent setpoint stream
    takeoff_needs_offboard_mode: bool   # ArduCopter takes off only in GUIDED
    offboard_takeoff: bool              # PX4 lifts off in OFFBOARD when the setpoint climbs
    unarmable_modes: tuple[str, ...] = ()  # ArduCopter arms in neither LAND nor BRAKE (mode.h allows_arming)
    default_rates_hz: dict[int, float] = field(default_factory=dict)
    params: dict[str, float] = field(default_factory=dict)

    # -- mode encoding ----------------------------------------------------------------------------------
    def custom_mode(self, mode: str) -> int:
        if self.autopilot == mavlink.MAV_AUTOPILOT_PX4:
            main, sub = PX4_MODES[mode]
            return (main << 16) | (sub << 24)
        return APM_MODES[mode]

    def mode_from_command(self, p1: float, p2: float, p3: float) -> str | None:
        """The mode a ``DO_SET_MODE(p1, p2, p3)`` asks for, or None if it names none."""
        if not int(p1) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return None
        if self.autopilot == mavlink.MAV_AUTOPILOT_PX4:
            main, sub = int(p2), int(p3) if p3 == p3 else 0
            for name, (m, s) in PX4_MODES.items():
                if m == main and (s == sub or (m != 4 and sub == 0)):
                    return name
            return None
        for name, number in APM_MODES.items():
            if number == int(p2):
                return name
        return None


_FAST = {mavlink.MAVLINK_MSG_ID_ATTITUDE: 50.0, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 30.0,
         mavlink.MAVLINK_MSG_ID_ODOMETRY: 30.0, mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0,
         mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0, mavlink.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
         mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0, mavlink.MAVLINK_MSG_ID_DISTANCE_SENSOR: 10.0,
         mavlink.MAVLINK_MSG_ID_HOME_POSITION: 0.5, mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: 1.0}

PX4 = Flavour(
    name="px4", autopilot=mavlink.MAV_AUTOPILOT_PX4, boot_mode="POSCTL", hold_mode="AUTO_LOITER",
    offboard_mode="OFFBOARD", takeoff_mode="AUTO_TAKEOFF", land_mode="AUTO_LAND", offboard_loss_s=1.0,
    leaves_offboard_on_loss=True, offboard_needs_stream=True, takeoff_needs_offboard_mode=False,
    offboard_takeoff=True,
    default_rates_hz=dict(_FAST),
    params={"MIS_TAKEOFF_ALT": 2.5, "COM_OF_LOSS_T": 1.0, "COM_DISARM_LAND": 2.0},
)

ARDUPILOT = Flavour(
    name="ardupilot", autopilot=mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, boot_mode="STABILIZE",
    hold_mode="LOITER", offboard_mode="GUIDED", takeoff_mode="GUIDED", land_mode="LAND", offboard_loss_s=3.0,
    leaves_offboard_on_loss=False, offboard_needs_stream=False, takeoff_needs_offboard_mode=True,
    offboard_takeoff=False, unarmable_modes=("LAND", "BRAKE", "RTL", "SMART_RTL"),
    default_rates_hz={}, params={"GUID_TIMEOUT": 3.0, "DISARM_DELAY": 2.0},
)

FLAVOURS: dict[str, Flavour] = {"px4": PX4, "ardupilot": ARDUPILOT}
