"""What the controller knows about its own loop: the measured frame rate and latency, the gains and
thresholds scheduled from them, and the filtered alignment errors with their trend.

* :class:`RateEstimator`: the frame period (between exposure times) and the frame latency (exposure to
  decision, on the vehicle clock) as running medians of the last frames: robust to a dropped frame or
  one late delivery.
* :func:`schedule`: a :class:`Schedule` for a (period, latency) pair.  The loop's dead time is the
  latency plus half a frame period (the command is held for one period).  The paper's gains were tuned
  for a 30 fps stream with little latency; a proportional position loop on a velocity-controlled vehicle
  keeps its phase margin while ``k_p * dead_time`` stays below about 0.35 rad, so the proportional and
  integral gains are scaled by ``min(boost, 0.35 / (k_p dead_time))`` per axis (``boost``: how much
  faster than the paper's gains the loops may be where the dead time allows it); the derivative term
  (differences of noisy pixels) is filtered over a time that grows with the frame period and its gain
  is scaled with the same factor.  Filter and settling times grow with the period so that "aligned"
  is always decided on several frames, and the forward approach slows with the dead time so that the
  vehicle does not overshoot the depth band before it sees that it is in it.
* :class:`AlignmentFilter`: exponential smoothing of Y_e, Z_e, psi_e and D with a trend (an
  alpha-beta tracker per channel) and the "aligned" decision: the filtered errors inside the thresholds,
  the errors predicted one dead time ahead inside them too, for ``settle_s`` without a break.

Everything here is pure and takes time explicitly.
"""

from __future__ import annotations

import collections
import math
import statistics
from dataclasses import dataclass, replace

from vehicles.base import Telemetry

#: Period and latency assumed before the first frames are measured (the paper's 30 fps camera, 120 ms).
DEFAULT_PERIOD_S = 1.0 / 30.0
DEFAULT_LATENCY_S = 0.12
#: Loop phase budget for the dead time: k_p * dead_time below this keeps the margin (rad).
DEAD_TIME_PHASE_RAD = 0.35


@dataclass(frozen=True)
class Schedule:
    """Gains and thresholds for one measured frame period and latency (see the module docstring)."""

    period_s: float
    latency_s: float
    dead_time_s: float
    gain_scale_y: float
    gain_scale_z: float
    gain_scale_yaw: float
    derivative_tau_s: float
    filter_tau_s: float
    settle_s: float
    approach_gain_per_s: float
    lost_grace_s: float

    @property
    def rate_hz(self) -> float:
        return 1.0 / self.period_s


def _scale(kp: float, dead_time_s: float, boost: float) -> float:
    if kp <= 0:
        return 1.0
    return min(boost, DEAD_TIME_PHASE_RAD / (kp * dead_time_s))


def schedule(period_s: float, latency_s: float, kp_y: float, kp_z: float, kp_yaw_per_rad: float,
             depth_gain_per_s: float = 1.0, boost: float = 1.0) -> Schedule:
    """The :class:`Schedule` for a measured frame ``period_s`` and ``latency_s``.

    ``kp_yaw_per_rad`` is the yaw loop's proportional gain expressed per radian of heading error
    ((rad/s) / rad), so that it can be compared with the lateral loops'.  ``boost`` (>= 1) asks for
    gains that many times the given ones where the dead time leaves room for them: the paper's gains
    are slow against the recirculation inside a box and gusts outside.
    """
    if not (math.isfinite(period_s) and period_s > 0 and math.isfinite(latency_s) and latency_s >= 0):
        raise ValueError(f"frame period and latency must be positive and finite, got {period_s!r}, {latency_s!r}")
    dead = latency_s + 0.5 * period_s
    return Schedule(
        period_s=period_s,
        latency_s=latency_s,
        dead_time_s=dead,
        gain_scale_y=_scale(kp_y, dead, boost),
        gain_scale_z=_scale(kp_z, dead, boost),
        gain_scale_yaw=_scale(kp_yaw_per_rad, dead, 1.0),
        derivative_tau_s=max(0.05, 1.5 * period_s),
        filter_tau_s=max(0.1, 2.0 * period_s),
        settle_s=max(0.15, 3.0 * period_s),
        approach_gain_per_s=min(depth_gain_per_s, DEAD_TIME_PHASE_RAD / dead),
        lost_grace_s=max(0.3, 4.0 * period_s),
    )


class RateEstimator:
    """Running medians of the frame period and latency over the last ``window`` frames."""

    def __init__(self, window: int = 15) -> None:
        self._periods: collections.deque[float] = collections.deque(maxlen=window)
        self._latencies: collections.deque[float] = collections.deque(maxlen=window)
        self._last_frame_s: float | None = None

    def add(self, frame_time_s: float, now_s: float) -> None:
        """A frame exposed at ``frame_time_s`` is decided on at ``now_s`` (vehicle clock)."""
        if not (math.isfinite(frame_time_s) and math.isfinite(now_s)):
            return
        if self._last_frame_s is not None:
            dt = frame_time_s - self._last_frame_s
            if 0.0 < dt < 2.0:  # a longer gap is a pause (a move), not the camera's rate
                self._periods.append(dt)
        self._last_frame_s = frame_time_s
        lat = now_s - frame_time_s
        if 0.0 <= lat < 2.0:
            self._latencies.append(lat)

    def forget_gap(self) -> None:
        """The next frame follows a pause (an odometry move): do not count the gap as a period."""
        self._last_frame_s = None

    @property
    def period_s(self) -> float:
        return statistics.median(self._periods) if len(self._periods) >= 3 else DEFAULT_PERIOD_S

    @property
    def latency_s(self) -> float:
        return statistics.median(self._latencies) if len(self._latencies) >= 3 else DEFAULT_LATENCY_S


class AttitudeHistory:
    """The vehicle's state of the last seconds (roll and pitch, and whatever else the caller adds), so that
    a frame is read with the state it was exposed at: a frame 120 ms old levelled with the attitude of now
    reads centimetres off while the vehicle pitches, and placed from the position of now it is off by the
    distance flown since (20 cm at 0.5 m/s and 250 ms of latency)."""

    def __init__(self, horizon_s: float = 1.0, max_gap_s: float = 0.5) -> None:
        self.horizon_s = horizon_s
        self.max_gap_s = max_gap_s  # rows further apart (an action ran between them) are not interpolated
        self._rows: collections.deque[tuple[float, ...]] = collections.deque()

    def add(self, t: float, *values: float) -> None:
        """A row at ``t``; one without a finite time, or not newer than the last, is left out."""
        if not math.isfinite(t) or self._rows and t <= self._rows[-1][0]:
            return
        self._rows.append((t, *values))
        while self._rows and self._rows[0][0] < t - self.horizon_s:
            self._rows.popleft()

    def at(self, t: float, default: tuple[float, ...], newest: tuple[float, ...] | None = None) -> tuple[float, ...]:
        """The values at ``t``, interpolated; ``default`` when ``t`` is outside the history or in a gap of
        more than ``max_gap_s`` between two rows (a move or turn ran there: no straight line between).
        ``newest`` (time first, as :meth:`add` takes it): a row read as the history's last when it is newer
        than the last one, without being added."""
        rows: collections.deque[tuple[float, ...]] | list[tuple[float, ...]] = self._rows
        if newest is not None and (not rows or newest[0] > rows[-1][0]):
            rows = [*self._rows, newest]
            while rows and rows[0][0] < newest[0] - self.horizon_s:
                rows.pop(0)
        if not rows or t > rows[-1][0] + 1e-6 or t < rows[0][0] - 1e-6:
            return default
        prev = rows[0]
        for row in rows:
            if row[0] >= t:
                if row[0] == prev[0]:
                    return tuple(row[1:])
                if row[0] - prev[0] > self.max_gap_s:
                    return default
                a = (t - prev[0]) / (row[0] - prev[0])
                return tuple(p + a * (q - p) for p, q in zip(prev[1:], row[1:]))
            prev = row
        return tuple(rows[-1][1:])

    @staticmethod
    def _pose_row(tel: Telemetry) -> tuple[float, ...]:
        p = tel.position_ned_m
        return (tel.roll_rad, tel.pitch_rad, p[0], p[1], p[2], math.cos(tel.yaw_rad), math.sin(tel.yaw_rad))

    def add_pose(self, tel: Telemetry) -> None:
        """A telemetry row as (roll, pitch, x, y, z, cos yaw, sin yaw), the layout :meth:`pose_at` reads."""
        self.add(tel.time_s, *self._pose_row(tel))

    def pose_at(self, t: float, tel: Telemetry) -> Telemetry:
        """``tel`` with the attitude and position of :meth:`add_pose` rows at ``t`` (``tel`` read as the newest
        row, not added); ``tel`` itself if not covered."""
        now = self._pose_row(tel)
        at = self.at(t, now, (tel.time_s, *now))
        if at == now:
            return tel
        roll, pitch, x, y, z, c, s = at
        return replace(tel, roll_rad=roll, pitch_rad=pitch, yaw_rad=math.atan2(s, c), position_ned_m=(x, y, z))


class _Track:
    """Alpha-beta tracker of one error channel: a smoothed value and its rate of change."""

    __slots__ = ("x", "v", "t")

    def __init__(self) -> None:
        self.x: float | None = None
        self.v = 0.0
        self.t = 0.0

    def update(self, z: float, t: float, tau_s: float) -> None:
        if self.x is None or not (0.0 < t - self.t <= 1.0):
            self.x, self.v, self.t = z, 0.0, t
            return
        dt = t - self.t
        a = 1.0 - math.exp(-dt / tau_s)
        b = a * a / (2.0 - a)  # critically damped alpha-beta pair
        pred = self.x + self.v * dt
        r = z - pred
        self.x = pred + a * r
        self.v += b * r / dt
        self.t = t


@dataclass(frozen=True)
class Filtered:
    """The filtered errors and their trends (per second)."""

    y_m: float
    z_m: float
    psi_px: float
    depth_m: float
    y_rate: float
    z_rate: float
    psi_rate: float
    depth_rate: float


class AlignmentFilter:
    """Filtered Y_e, Z_e, psi_e, D and the aligned decision on them (see the module docstring)."""

    def __init__(self) -> None:
        self._tracks = [_Track() for _ in range(4)]
        self._inside_since: float | None = None
        self._outliers = 0
        self.samples = 0

    def reset(self) -> None:
        self.__init__()

    def plausible(self, y_m: float, z_m: float, depth_m: float, t: float, gate_m: float = 0.25,
                  gate_ratio: float = 0.25, max_outliers: int = 4) -> bool:
        """Whether a new observation agrees with the track (a lone false detection elsewhere does not).

        A sighting farther than ``gate_m`` laterally or ``gate_ratio`` in depth from the prediction is an
        outlier; after ``max_outliers`` of them in a row the track is dropped and the next one accepted
        (the entrance really is there, or the track was wrong).
        """
        yt, zt, _, dt_ = self._tracks
        if yt.x is None or not (0.0 < t - yt.t <= 1.0):
            return True
        h = t - yt.t
        ok = (abs(y_m - (yt.x + yt.v * h)) < gate_m and abs(z_m - (zt.x + zt.v * h)) < gate_m
              and abs(depth_m - (dt_.x + dt_.v * h)) < gate_ratio * max(dt_.x, 0.3))
        if ok:
            self._outliers = 0
            return True
        self._outliers += 1
        if self._outliers > max_outliers:
            self.reset()
            return True
        return False

    def update(self, y_m: float, z_m: float, psi_px: float, depth_m: float, t: float, tau_s: float) -> Filtered:
        for tr, z in zip(self._tracks, (y_m, z_m, psi_px, depth_m)):
            tr.update(z, t, tau_s)
        self.samples += 1
        return self.value

    @property
    def value(self) -> Filtered:
        y, z, p, d = self._tracks
        return Filtered(y.x, z.x, p.x, d.x, y.v, z.v, p.v, d.v)

    def aligned(self, t: float, limits: tuple[float, float, float | None], band: tuple[float, float],
                sched: Schedule, min_samples: int = 3) -> bool:
        """Whether the filtered errors, and the errors one dead time ahead, have been within ``limits``
        (|Y|, |Z|, |psi| or None for no yaw check) for ``sched.settle_s``, and the filtered depth is inside
        ``band`` now (the vehicle may still be moving through the band: it keeps servoing as it enters)."""
        f = self.value
        if f.y_m is None:
            return False
        if not self.lined_up(limits, sched, 1.0) or self.samples < min_samples:
            self._inside_since = None
            return False
        if self._inside_since is None:
            self._inside_since = t
        return band[0] < f.depth_m < band[1] and t - self._inside_since >= sched.settle_s - 1e-9

    def lined_up(self, limits: tuple[float, float, float | None], sched: Schedule, factor: float) -> bool:
        """The filtered errors and their one-dead-time predictions within ``factor`` x ``limits``."""
        f = self.value
        if f.y_m is None:
            return False
        h = sched.dead_time_s + sched.period_s
        for val, rate, lim in ((f.y_m, f.y_rate, limits[0]), (f.z_m, f.z_rate, limits[1]),
                               (f.psi_px, f.psi_rate, limits[2])):
            if lim is not None and not (abs(val) < factor * lim and abs(val + rate * h) < factor * lim):
                return False
        return True


def relaxed(limits: tuple[float, float, float | None], band: tuple[float, float], waited_s: float,
            patience_s: float, ramp_s: float, max_factor: float
            ) -> tuple[tuple[float, float, float | None], tuple[float, float]]:
    """The "aligned" limits after ``waited_s`` of trying: as given for ``patience_s``, then |Y|, |Z| and the
    depth band's half-width growing linearly to ``max_factor`` times over ``ramp_s`` (the yaw limit stays).
    At 5-8 fps in gusts the filtered errors dither across the paper's 1.5 cm for a minute; the visual servo
    into the box corrects the rest, and the opening's clearance (15 / 11 cm) is ten times the threshold."""
    k = 1.0 + (max_factor - 1.0) * min(1.0, max(0.0, (waited_s - patience_s) / ramp_s))
    mid, half = 0.5 * (band[0] + band[1]), 0.5 * (band[1] - band[0])
    return (k * limits[0], k * limits[1], limits[2]), (mid - k * half, mid + k * half)
