"""The MAVLink backend: PX4 and ArduPilot through MAVSDK offboard (:class:`MavlinkVehicle`).

Vehicle URLs (``companion fly --vehicle URL``) are MAVSDK connection URLs: ``udpin://0.0.0.0:14540``,
``udpout://HOST:PORT``, ``tcpout://HOST:PORT``, ``serial:///dev/serial0:921600``; options as a query
(``?connect_timeout_s=20&setpoint_timeout_s=0.5``).  MAVSDK is imported only when a vehicle connects.
"""

from __future__ import annotations

from typing import Any

from vehicles.mavlink.profiles import ARDUPILOT, PX4, AutopilotProfile, profile_for
from vehicles.mavlink.vehicle import MavlinkVehicle

#: URL schemes this backend registers, with a line of help each.
SCHEMES = {
    "udpin": "udpin://0.0.0.0:PORT  MAVLink over UDP, listening (PX4 SITL sends to 14540)",
    "udpout": "udpout://HOST:PORT  MAVLink over UDP, sending to HOST (e.g. mavlink-router's server port)",
    "tcpout": "tcpout://HOST:PORT  MAVLink over TCP (e.g. ArduPilot SITL on 5760)",
    "serial": "serial:///dev/serial0:921600  MAVLink on a serial port (the flight controller's TELEM2)",
}
_OPTIONS = {"connect_timeout_s": (1.0, 120.0), "setpoint_timeout_s": (0.1, 5.0), "takeoff_height_m": (0.2, 20.0),
            "max_speed_m_s": (0.05, 10.0), "ready_timeout_s": (1.0, 600.0)}


def open_mavlink(scheme: str, rest: str, *, camera: Any = None, config: Any = None, **options: Any) -> MavlinkVehicle:
    """A :class:`MavlinkVehicle` for ``scheme://rest`` with a camera SOURCE (see :mod:`vehicles.cameras`)."""
    from companion.errors import ConfigError

    if not rest:
        raise ConfigError(f"{scheme}:// needs an address: {SCHEMES[scheme]}")
    kwargs: dict[str, float] = {}
    for key, value in options.items():
        if key not in _OPTIONS:
            raise ConfigError(f"unknown option {key!r} for {scheme}://; known: {', '.join(_OPTIONS)}")
        lo, hi = _OPTIONS[key]
        try:
            x = float(value)
        except (TypeError, ValueError):
            raise ConfigError(f"option {key}={value!r} must be a number") from None
        if not lo <= x <= hi:
            raise ConfigError(f"option {key}={value!r} must be in [{lo}, {hi}]")
        kwargs[key] = x
    source = None
    if camera is not None:
        from vehicles.cameras import CameraSource, open_camera

        source = camera if isinstance(camera, CameraSource) else open_camera(camera, config=config)
    return MavlinkVehicle(f"{scheme}://{rest}", camera=source, **kwargs)


def open_udpin(rest: str, **kw: Any) -> MavlinkVehicle:
    return open_mavlink("udpin", rest, **kw)


def open_udpout(rest: str, **kw: Any) -> MavlinkVehicle:
    return open_mavlink("udpout", rest, **kw)


def open_tcpout(rest: str, **kw: Any) -> MavlinkVehicle:
    return open_mavlink("tcpout", rest, **kw)


def open_serial(rest: str, **kw: Any) -> MavlinkVehicle:
    return open_mavlink("serial", rest, **kw)


__all__ = ["ARDUPILOT", "PX4", "AutopilotProfile", "MavlinkVehicle", "SCHEMES", "open_mavlink", "profile_for"]
