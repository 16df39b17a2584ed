"""Odometry moves flown by the controller itself: along a line to its end, held on the line; a turn in place.

A vehicle's own move (``Vehicle.move_relative``) is its autopilot's, and it may steer at the end point
alone (pursuit: the SITL's autopilot and our MAVLink backend's loop do), so that a gust pushes it off the
line and only a fraction of the push is taken back while the end is still far (moving at 0.5 m/s with
1.2 m to go, a 13 cm offset is corrected at about 5 cm/s).  Into the box and out of it the line is the
one through the opening's centre, with a few centimetres to spare on either side, so :func:`track`
steers back onto the line in proportion to the offset itself (``TrackGains.cross_gain_per_s``), damped on
the measured velocity across it (``TrackGains.cross_damping``), while moving along it, slowing in
proportion to what is left near the end, and :class:`MoveTracker` says when the move is done.  The half
turn inside the box is flown the same way (:class:`TurnInPlace`): back onto its point first, then round
at the turn rate while holding the point, done on the odometry's heading (the vehicle's own turn held its
position with its autopilot's gentle hold and took 5-16 s to finish beside a side wall; a vehicle whose
odometry drifts 2.5 cm/s sideways drifts into the wall meanwhile).  Positions are the odometry's (NED),
the command is level-frame (forward, right, down) at the vehicle's heading.  Pure.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from companion.control.decisions import Decision, Phase, TickInfo, Velocity
from companion.control.entry import Vec3, rot_z2, toward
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
#: a turn in place begins once within this share of its recentring distance of its point, or after
#: RECENTRE_MAX_S whatever the turbulence does (it swings the vehicle 1-3 cm: within 1.5 cm took the whole
#: 2 s on rig-24-7) ...
RECENTRE_DONE_RATIO = 0.67
RECENTRE_MAX_S = 1.5
#: ... pauses (its yaw rate zero, the hold on) while pushed farther than this share of the recentring
#: distance off its point, until back within it (the box's turbulence slid a turning vehicle 11-13 cm
#: toward a side wall at 90 deg/s, rig-24-7, rig-24-65), for TURN_PAUSE_MAX_S in all at most (a vehicle
#: pinned off its point turns all the same) ...
TURN_PAUSE_RATIO = 1.5
TURN_PAUSE_MAX_S = 3.0
#: ... and is done within this of its angle, turning slower than this (the exit's alignment holds the exit
#: heading to within a few degrees from there on)
TURN_DONE_RAD = math.radians(2.0)
TURN_DONE_RATE_RAD_S = 0.15
#: P gain on the angle left to turn (the yaw-rate command, at most the turn rate)
TURN_GAIN_PER_S = 2.0
#: The hold on the turn's point is damped on the measured horizontal velocity, this much of it taken off
#: the command: P alone on a 0.6 s velocity loop swung rig-25-61's vehicle, coming in at 10 cm/s, from
#: 6.5 cm on one side of its point to 8.5 cm on the other, into the side wall (damping ratio about
#: 0.5 -> 0.8 at the hold's 1.5 /s; a velocity bias of 2.5 cm/s costs a centimetre of offset)
HOLD_DAMPING = 0.5
#: A move or a turn that gets nowhere while told to is stalled (pinned against the box or the entrance's
#: edge: a tracked retrace pushed rig-24-85 against the edge for 20 s, 6 contacts, and a turn stood at 84 deg
#: against a side wall for 7 s): over STALL_WINDOW_S of commands of at least STALL_MOVE_M_S along the line
#: (STALL_TURN_RAD_S round) what is left shrank by less than STALL_MOVE_M (STALL_TURN_RAD, or half of what
#: was left, whichever is less: the turn's P commands under 0.3 rad/s on its last 8.6 deg, and rig-28-31's
#: square-up turn, pinned in the box's back corner 2.7 deg short, was told 0.09 rad/s for 28 s, never
#: counted as stalled, until the retrace timed out and it landed inside)
STALL_WINDOW_S = 3.0
STALL_MOVE_M_S = 0.05
STALL_MOVE_M = 0.03
STALL_TURN_RAD_S = 0.05
STALL_TURN_RAD = math.radians(6.0)
STALL_TURN_SHARE = 0.5


@dataclass(frozen=True)
class TrackGains:
    """Along the line: at most ``speed_m_s``, P ``along_gain_per_s`` near the end; across it (horizontal
    and vertical): P ``cross_gain_per_s`` less ``cross_damping`` times the measured velocity across it, at
    most ``cross_max_m_s``.  ``hold_back_m`` (low, high): while more than ``hold_back_left_m`` from the
    end, the speed along falls from full at an offset of ``low`` to none at ``high`` (into the box: held
    short of the opening while pushed far off its line).

    The cross gain and the damping: on a velocity loop of time constant tau (0.4-0.62 s in the SITL's
    airframes) the offset obeys tau x'' + (1 + D) x' + K x = 0, so that 2.4 /s damped by 0.5 has the damping
    ratio of 1.2 /s undamped (0.77 against 0.72 at 0.4 s, 0.61 against 0.58 at 0.62 s) at twice the
    stiffness: a gust the velocity loop lets through pushes the move off half as far.  With 1.2 /s alone,
    dark-7-47's exit move slid 5 cm sideways in 1.3 s, its command across still at 0.07 m/s; over hard seed
    7's 100 flights the exit plane was crossed at most 10.6 cm off centre sideways (6.2 cm with the damped
    2.4 /s), the least clearance 4.3 cm (8.1 cm)."""

    speed_m_s: float
    along_gain_per_s: float = 1.0
    cross_gain_per_s: float = 2.4
    cross_max_m_s: float = 0.2
    cross_damping: float = 0.5
    hold_back_m: tuple[float, float] | None = None
    hold_back_left_m: float = 0.0

    def __post_init__(self) -> None:
        if not self.cross_gain_per_s > 0.0 or not self.cross_max_m_s > 0.0 or not self.cross_damping >= 0.0:
            raise InvalidArgument(f"TrackGains: the cross gain and speed must be > 0 and the damping >= 0 (got "
                                  f"{self.cross_gain_per_s}, {self.cross_max_m_s}, {self.cross_damping})")
        if self.hold_back_m is not None and not 0.0 <= self.hold_back_m[0] < self.hold_back_m[1]:
            raise InvalidArgument(f"TrackGains.hold_back_m {self.hold_back_m!r}: give (low, high) with "
                                  f"0 <= low < high, metres")


@dataclass(frozen=True)
class TrackStep:
    """One step of a tracked move: the command, the distance left along the line, the offset from it, the
    command's speed along the line."""

    forward_m_s: float
    right_m_s: float
    down_m_s: float
    left_m: float
    off_m: float
    along_m_s: float


@dataclass
class Headway:
    """Whether a commanded motion gets anywhere: :attr:`stalled` once commanded at ``min_rate`` or more for
    ``window_s`` while what is left of it shrank by less than ``min_gain``, or than ``min_share`` of what
    was left, whichever is less (see ``STALL_*``); :attr:`arrived` instead when what is left is then under
    ``arrive_left`` (as near its end as the box or the air lets it)."""

    min_rate: float
    min_gain: float
    min_share: float = 1.0
    arrive_left: float = 0.0
    window_s: float = STALL_WINDOW_S
    stalled: bool = False
    arrived: bool = False
    _since: tuple[float, float] | None = None

    def update(self, t: float, left: float, rate: float) -> None:
        """At ``t``, ``left`` to go, commanded at ``rate``."""
        if abs(rate) < self.min_rate:
            self._since = None
        elif self._since is None:
            self._since = (t, left)
        elif t - self._since[0] >= self.window_s:
            need = min(self.min_gain, self.min_share * abs(self._since[1]))
            if abs(self._since[1]) - abs(left) < need:
                if left < self.arrive_left:
                    self.arrived = True
                else:
                    self.stalled = True
            self._since = (t, left)


def _direction(start: Vec3, end: Vec3) -> list[float]:
    """The unit vector from ``start`` to ``end``."""
    d = [b - a for a, b in zip(start, end)]
    length = math.sqrt(sum(c * c for c in d))
    if length < 1e-6:
        raise InvalidArgument("track: the line's start and end are the same point; give two points apart")
    return [c / length for c in d]


def track(start: Vec3, end: Vec3, position: Vec3, yaw_rad: float, gains: TrackGains,
          velocity_ned_m_s: Vec3 | None = None) -> TrackStep:
    """The level-frame velocity that flies ``position`` along the line ``start`` -> ``end`` toward ``end``
    and back onto the line (see the module), damped on ``velocity_ned_m_s`` (the measured velocity, NED)
    when given."""
    return _along(_direction(start, end), end, position, yaw_rad, gains, velocity_ned_m_s)


def _along(u: list[float], end: Vec3, position: Vec3, yaw_rad: float, gains: TrackGains,
           velocity_ned_m_s: Vec3 | None = None) -> TrackStep:
    """:func:`track` on the line through ``end`` along the unit vector ``u``."""
    to_end = [b - p for p, b in zip(position, end)]
    left = sum(a * b for a, b in zip(to_end, u))  # negative: past the end
    cross = [left * k - c for c, k in zip(to_end, u)]  # the position's offset from the line
    off = math.sqrt(sum(c * c for c in cross))
    g = gains
    speed = math.copysign(min(g.speed_m_s, g.along_gain_per_s * abs(left)), left)
    if g.hold_back_m is not None and left > g.hold_back_left_m:
        lo, hi = g.hold_back_m
        speed *= min(1.0, max(0.0, (hi - off) / (hi - lo)))
    back = [-g.cross_gain_per_s * c for c in cross]  # back onto the line ...
    if velocity_ned_m_s is not None:  # ... damped on the velocity across it
        va = sum(a * b for a, b in zip(velocity_ned_m_s, u))
        back = [b - g.cross_damping * (vv - va * uu) for b, vv, uu in zip(back, velocity_ned_m_s, u)]
    n = math.sqrt(sum(b * b for b in back))
    k = 1.0 if n <= g.cross_max_m_s else g.cross_max_m_s / n
    v = [speed * uu + k * b for uu, b in zip(u, back)]
    f, r = rot_z2(-yaw_rad, v[0], v[1])
    return TrackStep(f, r, v[2], left, off, speed)


@dataclass
class MoveTracker:
    """A tracked move from ``start`` to ``end``: :meth:`step` each tick until :attr:`done` (``headway``:
    whether it gets anywhere, :class:`Headway`).  ``arrive_left_m``: a move that gets nowhere with less than
    this left has arrived, as near its end as the air lets it (out of the box, the whole airframe past the
    entrance plane: rig-24-69's exit move, 0.45 m out, held 11 cm short of its end by the wind, had landed
    as a failure)."""

    start: Vec3
    end: Vec3
    gains: TrackGains
    arrive_left_m: float = 0.0
    done: bool = False

    def __post_init__(self) -> None:
        self._u = _direction(self.start, self.end)  # the line's direction, once
        self.headway = Headway(STALL_MOVE_M_S, STALL_MOVE_M, arrive_left=self.arrive_left_m)

    def step(self, position: Vec3, yaw_rad: float, velocity_level_m_s: tuple[float, float, float],
             t: float | None = None) -> TrackStep:
        """The command from ``position`` at heading ``yaw_rad``, moving at ``velocity_level_m_s`` (forward,
        right, down; the body FRD velocity taken as level will do); :attr:`done` once the end is reached;
        with the time ``t``, ``headway.stalled`` once it gets nowhere (:class:`Headway`)."""
        n, e = rot_z2(yaw_rad, velocity_level_m_s[0], velocity_level_m_s[1])
        s = _along(self._u, self.end, position, yaw_rad, self.gains, (n, e, velocity_level_m_s[2]))
        if t is not None:
            self.headway.update(t, s.left_m, s.along_m_s)
            if self.headway.arrived:
                self.done = True
                return s
        along = n * self._u[0] + e * self._u[1] + velocity_level_m_s[2] * self._u[2]
        if s.left_m < DONE_ALONG_M and abs(along) < DONE_SPEED_M_S:
            self.done = True
        return s


@dataclass
class TurnInPlace:
    """A turn by ``yaw_rad`` (positive clockwise from above) flown about ``point`` (odometry NED): while
    farther than ``recentre_m`` from it horizontally, back onto it first (see ``RECENTRE_*``); then round at up to
    ``rate_rad_s``, held on the point (P ``hold_gain_per_s`` damped by ``HOLD_DAMPING``, at most
    ``hold_max_m_s`` per axis), pausing
    while pushed off it (``TURN_PAUSE_RATIO``).  :meth:`step` each tick until :attr:`done`
    (``headway.stalled``: it got nowhere, :class:`Headway`; with less than ``arrive_left_rad`` left, it
    has arrived instead, as near its heading as the box lets it); the angle turned is counted on the
    odometry's heading, so a half turn is one whichever way the heading wraps."""

    point: Vec3
    yaw_rad: float
    rate_rad_s: float
    hold_gain_per_s: float
    hold_max_m_s: float
    recentre_m: float
    started_s: float
    arrive_left_rad: float = 0.0
    done: bool = False
    recentring: bool | None = None
    turning: bool = False
    paused: bool = False
    paused_s: float = 0.0
    turned_rad: float = 0.0

    def __post_init__(self) -> None:
        if not self.rate_rad_s > 0.0 or not self.hold_gain_per_s > 0.0 or not self.hold_max_m_s > 0.0:
            raise InvalidArgument(f"TurnInPlace: the turn rate, hold gain and hold speed must be > 0 (got "
                                  f"{self.rate_rad_s}, {self.hold_gain_per_s}, {self.hold_max_m_s})")
        self._last: tuple[float, float] | None = None  # (time, heading) of the last step while turning
        self.headway = Headway(STALL_TURN_RAD_S, STALL_TURN_RAD, STALL_TURN_SHARE, self.arrive_left_rad)

    def step(self, position: Vec3, yaw_rad: float, velocity_level_m_s: Vec3, t: float) -> BodyVelocity:
        """The command at ``t`` from ``position`` at heading ``yaw_rad``, moving at ``velocity_level_m_s``
        (forward, right, down; the body FRD velocity taken as level will do); :attr:`done` once turned."""
        f, r, d = toward(self.point, position, yaw_rad, self.hold_gain_per_s, self.hold_max_m_s)
        lim = self.hold_max_m_s
        f = max(-lim, min(lim, f - HOLD_DAMPING * velocity_level_m_s[0]))
        r = max(-lim, min(lim, r - HOLD_DAMPING * velocity_level_m_s[1]))
        off = math.hypot(self.point[0] - position[0], self.point[1] - position[1])  # toward a side wall
        if not self.turning:
            if self.recentring is None:  # decided once, on the first step
                self.recentring = off > self.recentre_m
            if self.recentring and off > self.recentre_m * RECENTRE_DONE_RATIO \
                    and t - self.started_s < RECENTRE_MAX_S:
                return BodyVelocity(f, r, d, 0.0)  # back onto the point first, the heading held
            self.turning = True
            self._last = (t, yaw_rad)
        last_t, last_yaw = self._last  # type: ignore[misc]
        step = math.remainder(yaw_rad - last_yaw, 2.0 * math.pi)
        rate = step / (t - last_t) if t - last_t > 1e-3 else math.inf
        self.turned_rad += step
        self._last = (t, yaw_rad)
        left = self.yaw_rad - self.turned_rad
        if abs(left) < TURN_DONE_RAD and abs(rate) < TURN_DONE_RATE_RAD_S:
            self.done = True
            return BodyVelocity(f, r, d, 0.0)
        if self.paused:
            self.paused_s += t - last_t
        self.paused = off > self.recentre_m * (1.0 if self.paused else TURN_PAUSE_RATIO) \
            and self.paused_s < TURN_PAUSE_MAX_S
        wz = 0.0 if self.paused else max(-self.rate_rad_s, min(self.rate_rad_s, TURN_GAIN_PER_S * left))
        self.headway.update(t, abs(left), wz)  # within its arrival either way
        if self.headway.arrived:
            self.done = True
            return BodyVelocity(f, r, d, 0.0)
        return BodyVelocity(f, r, d, wz)


class TrackedMoves:
    """The tracked moves of :class:`companion.control.passage.PassageController` (ENTER's into the box,
    EXIT's and RETRACE's out of it): one at a time, in its ``_tracker``; and its turns in place (TURN, the
    half turn in between, and RETRACE's square-up) in its ``_turner``."""

    def _turn(self: "PassageController", obs, tel: Telemetry, t: float) -> Decision:
        """TURN: half round about the entry line's point at the vehicle's depth along it (at most the turning
        point), back onto it first when the odometry sees the vehicle wander off it after the move in
        (recirculation, a wall's suction), so that the turning airframe keeps its clearance; then ALIGN_EXIT.
        At the height the box's floor gives (:meth:`corrected`), as the hold that follows."""
        tel = self.corrected(tel)
        if self._turner is None:
            point = tel.position_ned_m
            if self.entry.centre is not None and self.entry.axis_rad is not None:
                along = self.entry.along_and_off(point)[0]
                point = self.entry.point(min(along, self._turn_point_m()))
            # pinned short of the exit heading by less than ALIGN_EXIT's tolerance on it: turned
            self._turner = self._turn_in_place(point, math.pi, t, self.settings.exit_heading_tol_rad)
            self._exit_heading = tel.yaw_rad + math.pi
        cmd = self._turner.step(tel.position_ned_m, tel.yaw_rad, tel.velocity_body_m_s, t)
        if self._turner.headway.stalled:
            return self._stalled("the half turn", t, tel)
        if self.entry.centre is not None and self.entry.axis_rad is not None:
            _, lateral, vertical = self.entry.along_and_off(tel.position_ned_m)
            self.info = TickInfo(Phase.TURN, lateral, vertical)  # off the entry line
        if self._turner.done:
            self._inside_since = self._inside_since if self._inside_since is not None else t
            self._enter(Phase.ALIGN_EXIT, t)
        return self._turning(cmd)

    def _turn_in_place(self: "PassageController", point: Vec3, yaw_rad: float, t: float,
                       arrive_left_rad: float) -> TurnInPlace:
        """A turn by ``yaw_rad`` about ``point`` from ``t``, at the settings' rate, hold and recentring
        (``arrive_left_rad``: see :class:`TurnInPlace`)."""
        s = self.settings
        return TurnInPlace(point, yaw_rad, s.turn_rate_rad_s, s.turn_hold_gain_per_s, 2.0 * s.inside_hold_max_m_s,
                           s.recentre_off_m, t, arrive_left_rad)

    def _turning(self: "PassageController", cmd: BodyVelocity) -> Velocity:
        """A turn in place's command, within the limits but for its own rate (as the vehicle's turn had it)."""
        lim = self.config.limits
        return Velocity(cmd.clamped(lim.max_lateral_m_s, lim.max_vertical_m_s,
                                    max(self.settings.turn_rate_rad_s, lim.max_yaw_rate_rad_s)))

    @property
    def _clearance_m(self: "PassageController") -> tuple[float, float]:
        """The opening's clearance around the airframe on its line, sideways and vertically: the opening less
        the airframe, halved."""
        w, a = self.config.window, self.config.airframe
        return 0.5 * (w.width_m - a.size_m), 0.5 * (w.height_m - a.height_m)

    def _hold_back_m(self: "PassageController", low: float, high: float) -> tuple[float, float]:
        """The offsets from the line through the opening between which a move through it slows to a stop
        short of it: ``low`` and ``high`` times the clearance (the smaller of sideways and vertical)."""
        room = min(self._clearance_m)
        return low * room, high * room

    def _track(self: "PassageController", start: Vec3, end: Vec3, speed_m_s: float, tel: Telemetry,
               hold_back_m: tuple[float, float] | None = None, hold_back_left_m: float = 0.0,
               arrive_left_m: float = 0.0) -> None:
        """Fly from here along the line ``start`` -> ``end`` (odometry) to its end, held on the line, at the
        present heading (``hold_back_m``, ``hold_back_left_m``: see :class:`TrackGains`; ``arrive_left_m``:
        see :class:`MoveTracker`)."""
        self._tracker = MoveTracker(start, end, TrackGains(speed_m_s, hold_back_m=hold_back_m,
                                                           hold_back_left_m=hold_back_left_m), arrive_left_m)
        self._tracker_heading = tel.yaw_rad

    def _stalled(self: "PassageController", what: str, t: float, tel: Telemetry) -> Decision:
        """A move or turn of the controller's own that got nowhere: the phase fails (:meth:`_fail`)."""
        self._fail(f"{what} got nowhere for {STALL_WINDOW_S:g} s (pinned against the box?)", t, tel)
        return self._retrace(None, tel, t) if self.phase is Phase.RETRACE else self._land(None, tel, t)

    def _tracked(self: "PassageController", tel: Telemetry, t: float) -> Decision | None:
        """The tracked move's command now; None (and the move forgotten) once it is done; a landing (or the
        retrace) once it is stalled (:meth:`_stalled`)."""
        assert self._tracker is not None
        step = self._tracker.step(tel.position_ned_m, tel.yaw_rad, tel.velocity_body_m_s, t)
        if self._tracker.headway.stalled:
            self._tracker = None
            return self._stalled(f"the move in {self.phase.value}", t, tel)
        if self._tracker.done:
            self._tracker = None
            return None
        lim = self.config.limits
        wz = self._toward_heading(math.remainder(self._tracker_heading - tel.yaw_rad, 2.0 * math.pi))
        cmd = BodyVelocity(step.forward_m_s, step.right_m_s, step.down_m_s, wz)
        return Velocity(cmd.clamped(max(self._tracker.gains.speed_m_s, lim.max_lateral_m_s), lim.max_vertical_m_s,
                                    lim.max_yaw_rate_rad_s))
