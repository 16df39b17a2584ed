"""Telemetry messages of the scripted autopilot, built from the SITL world's true state.

Positions are the autopilot's local NED frame: world NED shifted so that the origin is where the vehicle
stood when the autopilot started (as a PX4/ArduPilot EKF origin at boot); headings are world yaw (the
world's x axis is north).  :func:`local_origin` gives that origin; the ``sim`` camera source uses the
same rule to go back from reported to world coordinates.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink

#: Home of the simulated field (PX4 SITL's default), degrees and metres AMSL.
HOME_LAT_DEG, HOME_LON_DEG, HOME_ALT_M = 47.397742, 8.545594, 488.0
_EARTH_R_M = 6378137.0
#: Sensors reported present, enabled and healthy in SYS_STATUS (MAVSDK's health checks read them).
SENSORS = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
           | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
           | mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_SENSOR_LASER_POSITION
           | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY | mavlink.MAV_SYS_STATUS_PREARM_CHECK)
CAPABILITIES = (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET)
_NAN21 = [math.nan] * 21
#: Two-cell pack, 4.2 V to 3.5 V per cell.
CELLS, CELL_FULL_V, CELL_EMPTY_V = 2, 4.2, 3.5


def local_origin(world) -> tuple[float, float, float]:
    """World NED of the autopilot's local origin: the vehicle's position before the world first steps."""
    return tuple(float(v) for v in world.pose().position_ned_m)


def _latlon(north_m: float, east_m: float) -> tuple[int, int]:
    lat = HOME_LAT_DEG + math.degrees(north_m / _EARTH_R_M)
    lon = HOME_LON_DEG + math.degrees(east_m / (_EARTH_R_M * math.cos(math.radians(HOME_LAT_DEG))))
    return int(round(lat * 1e7)), int(round(lon * 1e7))


class MessageBuilder:
    """Builds each streamable message from the current state (``name`` -> message)."""

    def __init__(self, mav: mavlink.MAVLink, origin: tuple[float, float, float]) -> None:
        self.mav = mav
        self.origin = origin

    def build(self, name: str, s) -> object:
        return getattr(self, "_" + name.lower())(s)

    # ``s`` is a :class:`sitl.mavlink.autopilot.State` snapshot
    def _attitude(self, s):
        p, q, r = s.rates_body
        return self.mav.attitude_encode(s.boot_ms, s.roll, s.pitch, s.yaw, p, q, r)

    def _attitude_quaternion(self, s):
        p, q, r = s.rates_body
        return self.mav.attitude_quaternion_encode(s.boot_ms, *s.quat_wxyz, p, q, r)

    def _local_position_ned(self, s):
        return self.mav.local_position_ned_encode(s.boot_ms, *s.local_ned, *s.velocity_ned)

    def _global_position_int(self, s):
        n, e, d = s.local_ned
        lat, lon = _latlon(n, e)
        vn, ve, vd = s.velocity_ned
        hdg = int(round(math.degrees(s.yaw) % 360.0 * 100)) % 36000
        return self.mav.global_position_int_encode(s.boot_ms, lat, lon, int(round((HOME_ALT_M - d) * 1000)),
                                                   int(round(-d * 1000)), int(round(vn * 100)),
                                                   int(round(ve * 100)), int(round(vd * 100)), hdg)

    def _odometry(self, s):
        vb = s.velocity_body
        p, q, r = s.rates_body
        return self.mav.odometry_encode(s.boot_ms * 1000, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD,
                                        *s.local_ned, list(s.quat_wxyz), *vb, p, q, r, _NAN21, _NAN21, 0,
                                        mavlink.MAV_ESTIMATOR_TYPE_VIO, 100)

    def _extended_sys_state(self, s):
        return self.mav.extended_sys_state_encode(mavlink.MAV_VTOL_STATE_UNDEFINED, s.landed_state)

    def _sys_status(self, s):
        mv = int(round(s.voltage_v * 1000))
        health = SENSORS if s.prearm_ok else SENSORS & ~mavlink.MAV_SYS_STATUS_PREARM_CHECK
        return self.mav.sys_status_encode(SENSORS, SENSORS, health, 200, mv, int(s.current_a * 100),
                                          int(round(s.battery_pct)), 0, 0, 0, 0, 0, 0)

    def _battery_status(self, s):
        cell_mv = int(round(s.voltage_v / CELLS * 1000))
        cells = [cell_mv] * CELLS + [65535] * (10 - CELLS)
        return self.mav.battery_status_encode(0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO,
                                              32767, cells, int(s.current_a * 100), -1, -1,
                                              int(round(s.battery_pct)))

    def _distance_sensor(self, s):
        cm = 65535 if not math.isfinite(s.range_down_m) else int(round(min(s.range_down_m, 8.0) * 100))
        return self.mav.distance_sensor_encode(s.boot_ms, 2, 800, cm, mavlink.MAV_DISTANCE_SENSOR_LASER, 0,
                                               mavlink.MAV_SENSOR_ROTATION_PITCH_270, 255)

    def _home_position(self, s):
        lat, lon = _latlon(0.0, 0.0)
        return self.mav.home_position_encode(lat, lon, int(HOME_ALT_M * 1000), 0.0, 0.0, 0.0,
                                             [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0)

    def _gps_raw_int(self, s):
        n, e, d = s.local_ned
        lat, lon = _latlon(n, e)
        return self.mav.gps_raw_int_encode(s.boot_ms * 1000, mavlink.GPS_FIX_TYPE_3D_FIX, lat, lon,
                                           int(round((HOME_ALT_M - d) * 1000)), 80, 120, 0, 65535, 14)

    def _ekf_status_report(self, s):
        flags = (mavlink.EKF_ATTITUDE | mavlink.EKF_VELOCITY_HORIZ | mavlink.EKF_VELOCITY_VERT
                 | mavlink.EKF_POS_HORIZ_REL | mavlink.EKF_POS_HORIZ_ABS | mavlink.EKF_POS_VERT_ABS
                 | mavlink.EKF_PRED_POS_HORIZ_REL | mavlink.EKF_PRED_POS_HORIZ_ABS)
        return self.mav.ekf_status_report_encode(flags, 0.05, 0.05, 0.05, 0.05, 0.0)

    def autopilot_version(self, flavour_name: str):
        version = (1 << 24) | (15 << 16) | (0 << 8) | 255 if flavour_name == "px4" else (4 << 24) | (5 << 16) | 255
        return self.mav.autopilot_version_encode(CAPABILITIES, version, 0, 0, 0, b"sitl\0\0\0\0", b"\0" * 8,
                                                 b"\0" * 8, 0, 0, 0x5175AD)
