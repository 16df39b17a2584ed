"""Where to look for the entrance when it is not in view: likely places first, then a widening sweep.

:func:`search_plan` orders the search: it starts on the bearing where the entrance most likely is (the
bearing at which it was last estimated, else the start's prior: the box is ahead of the start line), swings
first to the side of the image it was last seen leaving by, by the first amplitude only; then the same
narrow swing at other heights (an entrance ahead but above or below the view is likelier than one far
to the side: a start 1.7 m up and 2.5 m from an entrance 0.7 m up has it below the view, and the wide
yaw sweeps took the whole search time there; one 1.7 m up and 1.9 m from an entrance 0.6 m up has it
below the view until 0.6 m lower), and only then the wider yaw sweeps, back at the present height.  Every
height target lies inside the height window of :class:`HeightWindow`: never closer to the floor than the
range sensor's margin and never more than ``ControllerSettings.search_plan_below_start_m`` (0.6 m) below the
start height (re-acquiring an entrance never trades more height for it).

:class:`SearchPattern` flies a plan: yaw and height targets tracked on odometry yaw and the measured
height, a short dwell at each so that a frame or two of the camera (at the measured rate) sees it, and
the horizontal position where the search began held on the odometry to within 15 cm (``station``): an
autopilot that holds only a velocity drifts with gusts and wind, and a search of 40 s drifted 0.9 m
toward the box in a world of a slow velocity loop (``rig-21-0``), its entrance below the view at every
step.
Pure, time passed in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.control.entry import toward
from companion.geometry import wrap_angle
from vehicles.base import BodyVelocity, Telemetry


@dataclass(frozen=True)
class HeightWindow:
    """Heights (m above the floor, from the range sensor) the vehicle may use outside the box."""

    floor_margin_m: float
    low_m: float
    high_m: float

    @staticmethod
    def around(start_height_m: float, floor_margin_m: float, below_start_m: float,
               above_start_m: float) -> "HeightWindow":
        low = max(floor_margin_m, start_height_m - below_start_m)
        return HeightWindow(floor_margin_m, low, max(low, start_height_m + above_start_m))

    def clamp(self, h: float) -> float:
        return min(self.high_m, max(self.low_m, h))

    def guard(self, down_m_s: float, height_m: float | None, climb_m_s: float = 0.15) -> float:
        """A vertical command that never takes the vehicle below the floor margin (height_m: measured)."""
        if height_m is None:
            return min(down_m_s, 0.0)  # no range: never descend blind outside
        if height_m < self.floor_margin_m:
            return min(down_m_s, -climb_m_s)
        if height_m < self.low_m:
            return min(down_m_s, 0.0)
        return down_m_s

    def guard_floor(self, down_m_s: float, height_m: float | None, climb_m_s: float = 0.15) -> float:
        """A visual-servo vertical command (aligning on an entrance, which may sit below the window): only
        the floor margin bounds it, and only where the range sensor measures the height."""
        if height_m is None or height_m >= self.floor_margin_m:
            return down_m_s
        return min(down_m_s, -climb_m_s)

    def guard_move(self, down_m: float, height_m: float | None) -> float:
        """A move's down component limited so that it ends inside the window."""
        if height_m is None:
            return min(down_m, 0.0)
        lowest_down = height_m - self.low_m  # may be negative: then the move must climb
        return min(down_m, max(lowest_down, -(self.high_m - height_m)))


@dataclass(frozen=True)
class StartLine:
    """Where the search began (world NED, m) and the heading then.  Backing off to re-acquire a lost
    entrance never takes the vehicle more than ``behind_m`` behind that point along that heading: the room
    behind the start is unknown (a wall, the pilot), and eight back-offs of 0.4 m had walked a vehicle
    into the wall behind it."""

    north_m: float
    east_m: float
    yaw_rad: float
    behind_m: float

    @staticmethod
    def at(tel: Telemetry, behind_m: float) -> "StartLine":
        return StartLine(tel.position_ned_m[0], tel.position_ned_m[1], tel.yaw_rad, behind_m)

    def ahead_m(self, tel: Telemetry) -> float:
        """How far the vehicle is ahead of the start point along the start heading (negative: behind)."""
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        return (tel.position_ned_m[0] - self.north_m) * c + (tel.position_ned_m[1] - self.east_m) * s

    def back_off_m(self, tel: Telemetry, want_m: float) -> float:
        """How far (0 .. ``want_m``) the vehicle may back off along its present heading."""
        ahead = self.ahead_m(tel)
        per_m = math.cos(wrap_angle(tel.yaw_rad - self.yaw_rad))  # start-line metres lost per metre backed
        if per_m <= 1e-3:
            return want_m
        return min(want_m, max(0.0, (ahead + self.behind_m) / per_m))


#: Stages of a search plan (:attr:`SearchTarget.stage`): the narrow swing at the present height, the same
#: at other heights, the wider yaw sweeps.
NARROW, HEIGHTS, WIDE = 0, 1, 2


@dataclass(frozen=True)
class SearchTarget:
    yaw_rad: float      # odometry yaw to point at
    height_m: float | None  # height above the floor to hold (None: keep the present height)
    stage: int = NARROW  # NARROW, HEIGHTS or WIDE


def search_plan(current_yaw_rad: float, current_height_m: float | None, heights: HeightWindow,
                expected_bearing_rad: float | None, last_side: int = 0,
                amplitudes_rad: tuple[float, ...] = (math.radians(25), math.radians(50), math.radians(90),
                                                     math.radians(150)),
                height_steps_m: tuple[float, ...] = (0.3, -0.3, 0.6, -0.6)) -> list[SearchTarget]:
    """The ordered targets of a search (see the module docstring).

    ``expected_bearing_rad``: odometry yaw toward where the entrance most likely is (None: the present
    heading); ``last_side``: +1 if the entrance was last seen leaving the image on the right, -1 on the
    left, 0 unknown.
    """
    centre = current_yaw_rad if expected_bearing_rad is None else expected_bearing_rad
    first = 1 if last_side >= 0 else -1

    def sweep(amps: tuple[float, ...]) -> list[float]:
        out = [centre]
        for a in amps:
            out += [centre + first * a, centre - first * a]
        return out + [centre]

    near, wide = amplitudes_rad[:1], amplitudes_rad[1:]
    plan = [SearchTarget(wrap_angle(y), None) for y in sweep(near)]
    if current_height_m is None:
        return plan + [SearchTarget(wrap_angle(y), None, WIDE) for y in sweep(wide)[1:]]
    home = heights.clamp(current_height_m)
    seen: set[float] = {round(home, 2)}
    for dh in height_steps_m:
        h = heights.clamp(current_height_m + dh)
        if round(h, 2) in seen:
            continue
        seen.add(round(h, 2))
        plan += [SearchTarget(wrap_angle(y), h, HEIGHTS) for y in sweep(near)]
    return plan + [SearchTarget(wrap_angle(y), home, WIDE) for y in sweep(wide)]


@dataclass(frozen=True)
class Station:
    """A horizontal position held on the odometry (world NED north, east) to within ``slack_m``: beyond it,
    P at ``gain_per_s`` on the distance past the slack, at most ``max_m_s`` per axis of the level frame.
    A drift inside the slack is left alone (a few centimetres change no view; a vehicle corrected for
    them flew another search, and two random-7 flights that glimpsed their entrance in it no longer did)."""

    north_m: float
    east_m: float
    gain_per_s: float
    max_m_s: float
    slack_m: float

    @staticmethod
    def at(tel: Telemetry, gain_per_s: float, max_m_s: float, slack_m: float) -> "Station":
        return Station(float(tel.position_ned_m[0]), float(tel.position_ned_m[1]), gain_per_s, max_m_s, slack_m)

    def velocity(self, tel: Telemetry) -> tuple[float, float]:
        """Forward and right (level frame) back toward the station: zero within the slack."""
        p = tel.position_ned_m
        d = math.hypot(self.north_m - p[0], self.east_m - p[1])
        if d <= self.slack_m:
            return 0.0, 0.0
        k = self.gain_per_s * (d - self.slack_m) / d  # P on the distance past the slack
        f, r, _ = toward((self.north_m, self.east_m, p[2]), p, tel.yaw_rad, k, self.max_m_s)
        return f, r


class SearchPattern:
    """Flies a :func:`search_plan`: P control of yaw and height toward each target, a dwell at each."""

    yaw_tolerance_rad = math.radians(3.0)
    height_tolerance_m = 0.05

    def __init__(self, plan: list[SearchTarget], heights: HeightWindow, yaw_rate_rad_s: float,
                 vertical_m_s: float, dwell_s: float, station: Station | None = None) -> None:
        self.plan = plan
        self.station = station
        self.heights = heights
        self.yaw_rate_rad_s = yaw_rate_rad_s
        self.vertical_m_s = vertical_m_s
        self.dwell_s = dwell_s
        self.index = 0
        self._reached_at: float | None = None

    @property
    def done(self) -> bool:
        return self.index >= len(self.plan)

    @property
    def target(self) -> SearchTarget | None:
        return None if self.done else self.plan[self.index]

    @property
    def flying_heights(self) -> bool:
        """Still in its narrow swings or its height steps (not yet at the wide sweeps, not done)."""
        return not self.done and self.plan[self.index].stage <= HEIGHTS

    def command(self, tel: Telemetry, t: float) -> BodyVelocity:
        """The velocity for this tick (hover once the plan is exhausted)."""
        while not self.done:
            tgt = self.plan[self.index]
            dyaw = wrap_angle(tgt.yaw_rad - tel.yaw_rad)
            dh = 0.0 if tgt.height_m is None or tel.height_m is None else tgt.height_m - tel.height_m
            if abs(dyaw) <= self.yaw_tolerance_rad and abs(dh) <= self.height_tolerance_m:
                if self._reached_at is None:
                    self._reached_at = t
                if t - self._reached_at >= self.dwell_s:
                    self.index += 1
                    self._reached_at = None
                    continue
                return self._held(0.0, 0.0, tel)
            self._reached_at = None
            wz = max(-self.yaw_rate_rad_s, min(self.yaw_rate_rad_s, 2.0 * dyaw))
            if abs(dyaw) > self.yaw_tolerance_rad:
                wz = math.copysign(max(abs(wz), math.radians(5.0)), wz)
            else:
                wz = 0.0
            vz = max(-self.vertical_m_s, min(self.vertical_m_s, -1.5 * dh))
            return self._held(vz, wz, tel)
        return self._held(0.0, 0.0, tel)

    def _held(self, down_m_s: float, yaw_rate_rad_s: float, tel: Telemetry) -> BodyVelocity:
        f, r = (0.0, 0.0) if self.station is None else self.station.velocity(tel)
        return BodyVelocity(f, r, self.heights.guard(down_m_s, tel.height_m), yaw_rate_rad_s)
