"""The async vehicle abstraction: one interface for the SITL world, a DJI Tello and MAVLink autopilots.

A mission drives a :class:`Vehicle` through a small set of calls:

* ``async with vehicle:`` connects and, on the way out, lands if still flying and closes;
* :meth:`Vehicle.takeoff`, :meth:`Vehicle.land`, :meth:`Vehicle.hold`, :meth:`Vehicle.emergency_stop`;
* :meth:`Vehicle.send_velocity`: a body-velocity setpoint (FRD, m/s, rad/s) that holds until the next
  one, the way Tello ``rc`` sticks latch and MAVSDK offboard setpoints stream.  Every backend keeps a
  dead-man timer: no setpoint for :attr:`Vehicle.setpoint_timeout_s` and the vehicle holds;
* :meth:`Vehicle.move_relative` and :meth:`Vehicle.turn`: moves by the vehicle's own odometry that
  return when done (Tello ``go``/``cw``, MAVSDK offboard position, the simulator's position loop);
* :meth:`Vehicle.telemetry`: the latest attitude, odometry and status, without waiting;
  :meth:`Vehicle.telemetry_history`: the rows of the last second as they arrived (optional: a frame is
  read with the attitude it was exposed at, which the rows at the controller's own ticks, a camera
  period apart, do not give while the vehicle pitches);
* :meth:`Vehicle.frames`: camera frames with the vehicle-clock time of their exposure;
* :meth:`Vehicle.clock`: the vehicle's clock, the one frames and telemetry are stamped with (simulated
  time for the SITL, ``time.monotonic()`` for real vehicles).

Backends implement the abstract methods; unit conversion (Tello cm and rc -100..100, MAVLink units)
happens inside the backend alone.  A backend written outside this repository that implements this
class can be flown by ``companion.mission.fly``.
"""

from __future__ import annotations

import abc
import collections
import math
import threading
from dataclasses import dataclass
from types import TracebackType
from typing import AsyncIterator

import numpy as np

from companion.config import Box, CameraModel, CameraMount, Window
from companion.errors import InvalidArgument, PassageError, PassageTimeout


class VehicleError(PassageError):
    """A vehicle refused a command, lost its link or failed; the message says what to do."""


class VehicleTimeout(VehicleError, PassageTimeout):
    """The vehicle did not answer or finish in time."""


class VehicleConnectionError(VehicleError):
    """The vehicle could not be reached, or the link to it was lost."""


class CommandRejected(VehicleError):
    """The vehicle answered a command with an error (not armed, out of range, low battery ...)."""


class NotFlying(VehicleError):
    """A flight command was sent to a vehicle that is on the ground (take off first)."""


@dataclass(frozen=True)
class BodyVelocity:
    """A velocity setpoint in the body FRD frame (x forward, y right, z down) and a yaw rate.

    Positive ``yaw_rate_rad_s`` turns clockwise seen from above (FRD z down).
    """

    forward_m_s: float = 0.0
    right_m_s: float = 0.0
    down_m_s: float = 0.0
    yaw_rate_rad_s: float = 0.0

    def __post_init__(self) -> None:
        for name in ("forward_m_s", "right_m_s", "down_m_s", "yaw_rate_rad_s"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise InvalidArgument(f"BodyVelocity.{name} must be a finite number (m/s, rad/s), got {value!r}")

    def as_tuple(self) -> tuple[float, float, float, float]:
        return (self.forward_m_s, self.right_m_s, self.down_m_s, self.yaw_rate_rad_s)

    def clamped(self, max_horizontal_m_s: float, max_vertical_m_s: float,
                max_yaw_rate_rad_s: float) -> "BodyVelocity":
        """The same direction, limited: horizontal speed by magnitude, vertical and yaw per axis."""
        h = math.hypot(self.forward_m_s, self.right_m_s)
        k = 1.0 if h <= max_horizontal_m_s or h == 0 else max_horizontal_m_s / h
        clip = lambda v, m: max(-m, min(m, v))  # noqa: E731
        return BodyVelocity(self.forward_m_s * k, self.right_m_s * k,
                            clip(self.down_m_s, max_vertical_m_s),
                            clip(self.yaw_rate_rad_s, max_yaw_rate_rad_s))


#: Zero velocity: hover.
HOVER = BodyVelocity()


@dataclass(frozen=True)
class PassageGeometry:
    """The passage as a vehicle knows it from its own world (a simulator does): the entrance and the box."""

    window: Window
    box: Box


@dataclass(frozen=True)
class Telemetry:
    """The latest state a vehicle reports, on the vehicle clock.

    ``position_ned_m`` is the vehicle's own odometry (it drifts), relative to where it was switched on,
    north-east-down; ``velocity_body_m_s`` is FRD.  ``height_m`` is above the ground under the vehicle
    where a range sensor gives it, else None.
    """

    time_s: float
    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    yaw_rad: float = 0.0
    position_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    velocity_body_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    height_m: float | None = None
    battery_pct: float | None = None
    flying: bool = False


class TelemetryLog:
    """The telemetry rows of the last ``horizon_s`` (vehicle clock), oldest first, for a backend's
    :meth:`Vehicle.telemetry_history`: :meth:`add` from the receiver as rows arrive (a row without a
    finite time, or not newer than the last, is ignored), :meth:`since` from the mission.  Appends and reads are safe across threads
    (a backend's receiver thread and the event loop)."""

    def __init__(self, horizon_s: float = 1.5) -> None:
        if not horizon_s > 0:
            raise InvalidArgument(f"horizon_s must be > 0, got {horizon_s!r}")
        self.horizon_s = float(horizon_s)
        self._rows: collections.deque[Telemetry] = collections.deque()
        self._lock = threading.Lock()

    def add(self, tel: Telemetry) -> None:
        with self._lock:
            rows = self._rows
            if not math.isfinite(tel.time_s) or rows and tel.time_s <= rows[-1].time_s:
                return
            rows.append(tel)
            while rows[0].time_s < tel.time_s - self.horizon_s:
                rows.popleft()

    def since(self, time_s: float) -> tuple[Telemetry, ...]:
        """The rows newer than ``time_s``, oldest first."""
        with self._lock:
            rows = tuple(self._rows)
        i = len(rows)
        while i and rows[i - 1].time_s > time_s:
            i -= 1
        return rows[i:]


@dataclass(frozen=True, eq=False)
class Frame:
    """One camera image: BGR uint8 H x W x 3, the vehicle-clock time of its exposure, a sequence number."""

    image: np.ndarray
    time_s: float
    seq: int


class Vehicle(abc.ABC):
    """Abstract async vehicle.  See the module docstring for the contract."""

    #: Seconds without a velocity setpoint after which the backend holds on its own.
    setpoint_timeout_s: float = 0.5
    #: Whether cutting the motors (:meth:`emergency_stop`) is a safe answer to an operator who signals
    #: twice (see :mod:`companion.signals`): True only where a fall hurts nobody (a simulator).  A real
    #: backend leaves it False unless it knows better; the landing then goes on.
    emergency_stop_safe: bool = False

    @property
    @abc.abstractmethod
    def name(self) -> str:
        """A short human-readable name (``sim``, ``tello 192.168.10.1``, ``mavlink udpin://...``)."""

    @property
    def camera(self) -> CameraModel | None:
        """The camera model if the backend knows it (the simulator does), else None (use the config)."""
        return None

    @property
    def camera_mount(self) -> CameraMount | None:
        """Where the camera sits on the body (tilt, offset) if the backend knows it (the simulator does),
        else None (use the config's ``camera_mount``)."""
        return None

    @property
    def passage_geometry(self) -> PassageGeometry | None:
        """The entrance and box of the vehicle's world if the backend knows them (the simulator does).

        ``fly()`` flies with it by default and says so when it differs from the config's (see
        :func:`companion.mission.fly`, ``geometry=``).
        """
        return None

    # -- life cycle ---------------------------------------------------------------------------------
    @abc.abstractmethod
    async def connect(self) -> None:
        """Open the link; raise :class:`VehicleConnectionError` or :class:`VehicleTimeout` on failure."""

    @abc.abstractmethod
    async def close(self) -> None:
        """Release sockets, tasks and decoders.  Safe to call twice."""

    async def __aenter__(self) -> "Vehicle":
        await self.connect()
        return self

    async def __aexit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                        tb: TracebackType | None) -> None:
        try:
            if self.telemetry().flying:
                await self.land()
        finally:
            await self.close()

    # -- flight -------------------------------------------------------------------------------------
    @abc.abstractmethod
    async def takeoff(self, height_m: float | None = None) -> None:
        """Take off and hover (at ``height_m`` above the ground where the backend can choose)."""

    @abc.abstractmethod
    async def land(self) -> None:
        """Land where the vehicle is and return once on the ground."""

    @abc.abstractmethod
    async def hold(self) -> None:
        """Stop and hover in place (zero velocity setpoint, or the autopilot's hold mode)."""

    @abc.abstractmethod
    async def send_velocity(self, command: BodyVelocity) -> None:
        """Set the body-velocity setpoint; it holds until the next one or the dead-man timeout."""

    @abc.abstractmethod
    async def move_relative(self, forward_m: float, right_m: float, down_m: float,
                            speed_m_s: float) -> None:
        """Fly to a point given in the current level frame by odometry; return when there."""

    @abc.abstractmethod
    async def turn(self, yaw_rad: float, rate_rad_s: float) -> None:
        """Turn in place by ``yaw_rad`` (positive clockwise from above); return when done."""

    @abc.abstractmethod
    async def emergency_stop(self) -> None:
        """Cut the motors now.  For a vehicle about to hurt someone, not for ending a flight."""

    # -- sensing ------------------------------------------------------------------------------------
    @abc.abstractmethod
    def telemetry(self) -> Telemetry:
        """The latest telemetry, without waiting."""

    def telemetry_history(self, since_s: float) -> tuple[Telemetry, ...]:
        """The telemetry rows newer than ``since_s`` (vehicle clock) of about the last second, oldest
        first, as the backend received them (a :class:`TelemetryLog`); empty when the backend keeps none,
        and the mission then reads a frame's attitude off the telemetry of its own ticks alone."""
        return ()

    @abc.abstractmethod
    def frames(self) -> AsyncIterator[Frame]:
        """Camera frames in time order.

        Each pull yields the newest frame not yet yielded; a backend with its own receiver keeps only the
        newest decoded frame, so frames a slow consumer missed show up as gaps in :attr:`Frame.seq`.
        A backend raises :class:`VehicleTimeout` when its camera delivers nothing for a few seconds.
        """

    @abc.abstractmethod
    def clock(self) -> float:
        """Seconds on the vehicle clock (the clock of :attr:`Frame.time_s` and :attr:`Telemetry.time_s`)."""
