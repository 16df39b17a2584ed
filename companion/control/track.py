"""A straight odometry move flown by the controller itself: along a line to its end, held on the line.

A vehicle's own move (``Vehicle.move_relative``) is its autopilot's, and it may steer at the end point
alone (pursuit: the SITL's autopilot and our MAVLink backend's loop do), so that a gust pushes it off the
line and only a fraction of the push is taken back while the end is still far (moving at 0.5 m/s with
1.2 m to go, a 13 cm offset is corrected at about 5 cm/s).  Into the box and out of it the line is the
one through the opening's centre, with a few centimetres to spare on either side, so :func:`track`
steers back onto the line in proportion to the offset itself (``TrackGains.cross_gain_per_s``) while
moving along it, slowing in proportion to what is left near the end, and :class:`MoveTracker` says when
the move is done.  Positions are the odometry's (NED), the command is level-frame (forward, right, down)
at the vehicle's heading.  Pure.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from companion.control.decisions import Velocity
from companion.control.entry import Vec3, rot_z2
from companion.errors import InvalidArgument
from vehicles.base import BodyVelocity, Telemetry

if TYPE_CHECKING:
    from companion.control.passage import PassageController

#: the move is done once within this distance of its end along the line, or past it, wherever it is across
#: the line (turbulence inside the box swings a slow vehicle by 5-10 cm: waiting for it to settle within a
#: few centimetres of the end took up to 15 s; what follows a move holds a position of its own) ...
DONE_ALONG_M = 0.05
#: ... and moving along it slower than this (a landing begun at 0.38 m/s out of the exit move never
#: touched down in the SITL)
DONE_SPEED_M_S = 0.15


@dataclass(frozen=True)
class TrackGains:
    """Along the line: at most ``speed_m_s``, P ``along_gain_per_s`` near the end; across it (horizontal
    and vertical): P ``cross_gain_per_s``, at most ``cross_max_m_s``."""

    speed_m_s: float
    along_gain_per_s: float = 1.0
    cross_gain_per_s: float = 1.2
    cross_max_m_s: float = 0.2


@dataclass(frozen=True)
class TrackStep:
    """One step of a tracked move: the command, the distance left along the line, the offset from it."""

    forward_m_s: float
    right_m_s: float
    down_m_s: float
    left_m: float
    off_m: float


def _direction(start: Vec3, end: Vec3) -> list[float]:
    """The unit vector from ``start`` to ``end``."""
    d = [b - a for a, b in zip(start, end)]
    length = math.sqrt(sum(c * c for c in d))
    if length < 1e-6:
        raise InvalidArgument("track: the line's start and end are the same point; give two points apart")
    return [c / length for c in d]


def track(start: Vec3, end: Vec3, position: Vec3, yaw_rad: float, gains: TrackGains) -> TrackStep:
    """The level-frame velocity that flies ``position`` along the line ``start`` -> ``end`` toward ``end``
    and back onto the line (see the module)."""
    return _along(_direction(start, end), end, position, yaw_rad, gains)


def _along(u: list[float], end: Vec3, position: Vec3, yaw_rad: float, gains: TrackGains) -> TrackStep:
    """:func:`track` on the line through ``end`` along the unit vector ``u``."""
    to_end = [b - p for p, b in zip(position, end)]
    left = sum(a * b for a, b in zip(to_end, u))  # negative: past the end
    cross = [left * k - c for c, k in zip(to_end, u)]  # the position's offset from the line
    off = math.sqrt(sum(c * c for c in cross))
    g = gains
    speed = math.copysign(min(g.speed_m_s, g.along_gain_per_s * abs(left)), left)
    k = 0.0 if off <= 1e-9 else min(g.cross_gain_per_s * off, g.cross_max_m_s) / off
    v = [speed * uu - k * c for uu, c in zip(u, cross)]
    f, r = rot_z2(-yaw_rad, v[0], v[1])
    return TrackStep(f, r, v[2], left, off)


@dataclass
class MoveTracker:
    """A tracked move from ``start`` to ``end``: :meth:`step` each tick until :attr:`done`."""

    start: Vec3
    end: Vec3
    gains: TrackGains
    done: bool = False

    def __post_init__(self) -> None:
        self._u = _direction(self.start, self.end)  # the line's direction, once

    def step(self, position: Vec3, yaw_rad: float, velocity_level_m_s: tuple[float, float, float]) -> TrackStep:
        """The command from ``position`` at heading ``yaw_rad``, moving at ``velocity_level_m_s`` (forward,
        right, down; the body FRD velocity taken as level will do); :attr:`done` once the end is reached."""
        s = _along(self._u, self.end, position, yaw_rad, self.gains)
        n, e = rot_z2(yaw_rad, velocity_level_m_s[0], velocity_level_m_s[1])
        along = n * self._u[0] + e * self._u[1] + velocity_level_m_s[2] * self._u[2]
        if s.left_m < DONE_ALONG_M and abs(along) < DONE_SPEED_M_S:
            self.done = True
        return s


class TrackedMoves:
    """The tracked moves of :class:`companion.control.passage.PassageController` (ENTER's into the box,
    EXIT's out of it): one at a time, in its ``_tracker``."""

    def _track(self: "PassageController", start: Vec3, end: Vec3, speed_m_s: float, tel: Telemetry) -> None:
        """Fly from here along the line ``start`` -> ``end`` (odometry) to its end, held on the line, at the
        present heading."""
        self._tracker = MoveTracker(start, end, TrackGains(speed_m_s))
        self._tracker_heading = tel.yaw_rad

    def _tracked(self: "PassageController", tel: Telemetry) -> Velocity | None:
        """The tracked move's command now; None (and the move forgotten) once it is done."""
        assert self._tracker is not None
        step = self._tracker.step(tel.position_ned_m, tel.yaw_rad, tel.velocity_body_m_s)
        if self._tracker.done:
            self._tracker = None
            return None
        lim = self.config.limits
        wz = self._toward_heading(math.remainder(self._tracker_heading - tel.yaw_rad, 2.0 * math.pi))
        cmd = BodyVelocity(step.forward_m_s, step.right_m_s, step.down_m_s, wz)
        return Velocity(cmd.clamped(max(self._tracker.gains.speed_m_s, lim.max_lateral_m_s), lim.max_vertical_m_s,
                                    lim.max_yaw_rate_rad_s))
