"""Vehicles the companion module can fly: the abstract :class:`Vehicle` and its backends.

Backends are imported lazily (``vehicles.sim`` needs MuJoCo, the Tello backend PyAV, the MAVLink backend
MAVSDK) so that importing this package costs nothing and optional dependencies stay optional.
"""

from vehicles.base import (
    HOVER,
    BodyVelocity,
    CommandRejected,
    Frame,
    NotFlying,
    PassageGeometry,
    Telemetry,
    Vehicle,
    VehicleConnectionError,
    VehicleError,
    VehicleTimeout,
)

__all__ = [
    "HOVER",
    "BodyVelocity",
    "CommandRejected",
    "Frame",
    "NotFlying",
    "PassageGeometry",
    "Telemetry",
    "Vehicle",
    "VehicleConnectionError",
    "VehicleError",
    "VehicleTimeout",
]
