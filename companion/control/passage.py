"""The passage phase machine: the paper's two flow charts as one pure, time-stepped controller.

TAKEOFF -> SEARCH -> ALIGN -> ENTER -> TURN -> ALIGN_EXIT -> EXIT -> LAND | HOLD  (or RETRACE out)

* SEARCH (:mod:`companion.control.search`): entrance not in view: hover for ``search_hold_s``, then look
  where it most likely is (the bearing it was last estimated at, else the start heading; first toward the
  side it was last seen leaving by), sweep in yaw with a growing amplitude, then at other heights, all
  inside the height window (floor margin from ``Telemetry.height_m``, bounded around the start height);
  swept without a sighting after glimpses placed the entrance, advance once, boundedly, toward that
  estimate and search again from there (:mod:`companion.control.reacquire`).
* ALIGN (Part 1, Eq. 10-14): PID on Y_e, Z_e and the yaw error while closing in on the band
  (D_t1, D_t2); the forward speed is the paper's constant C far from the band, slowing in proportion to
  the depth error near it ("align while approaching"), and negative when closer than D_t1.  Aligned is
  decided on the filtered errors and their trend (:class:`companion.control.estimate.AlignmentFilter`):
  inside the paper's thresholds, and still inside one dead time ahead, for a settling time; and it commits
  only to an entrance the multi-frame confirmer has confirmed (``obs.extra["confirmed"]`` seen since the
  search found it, not ``["contradicted"]`` since); after ``align_patience_s`` the limits widen (relaxed()).
* ENTER: a visual servo while the entrance is in view (forward at ``enter_speed_m_s``, PID on Y_e and Z_e,
  stopping forward motion when pushed off the line; a contradicted detection is not steered on), then,
  once the entrance is closer than
  ``enter_blind_depth_m`` or out of view, on by odometry to the turning point inside the box (the middle
  of the box's free depth) along the entry line through the entrance centre estimated in the odometry
  frame (along the heading when the trapezoid says it faces the entrance squarely, else along the
  bearing ALIGN set off on), flown by the controller and held on that line, held short of the opening
  while pushed far off it (:mod:`companion.control.track`).
* TURN: turn by pi on odometry to face the exit (not by solvePnP's normal: IPPE's ambiguity at 1.6 m),
  flown by the controller about the entry line's point (back onto it first, pausing while pushed off it).
* ALIGN_EXIT, EXIT and RETRACE, the way out (:mod:`companion.control.leaving`): Part 2's alignment on the
  exit, the move out through it, or, exit not seen, out along the entry line by odometry.  Then LAND or
  HOLD (``config.end_action``).

Each observation is read from the pose its frame was exposed at, and its errors (Y_e, Z_e, D) are
carried to the vehicle's pose of now by the odometry before the PIDs and the filter see them
(:meth:`PassageController._errors_now`): the loops act on where the target is now, not where it was a
latency ago.  Gains, filter times, settling time and the approach gain are scheduled from the measured
frame rate and latency (:func:`companion.control.estimate.schedule`).  Failsafes: target lost outside
(the last lateral command without forward motion for a grace time, hover, then close in on it if it was
lost far away, else back off (:mod:`.reacquire`), and search again), per-phase timeouts,
``timeouts.outside_s`` for SEARCH and ALIGN together, the mission's (inside the box: retrace), vehicle
errors: every failure ends in LAND.

The controller is pure: :meth:`PassageController.step` takes (observation, telemetry, time, the frame's
exposure time) and returns what to do: a velocity setpoint, or an action the caller executes (take-off,
the moves outside, landing, hold) and reports back on with :meth:`PassageController.action_done` or
:meth:`PassageController.action_failed`.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable
from dataclasses import dataclass, field

from companion.config import MissionConfig, PidGains
from companion.control.approach import approach_speed, coast
from companion.control.decisions import (INSIDE, Action, ControllerSettings, Decision, Hold, Land, Move,  # noqa: F401
                                        Outcome, Phase, Takeoff, TickInfo, Velocity)
from companion.control.entry import EntryPath, level_delta, rot_z2
from companion.control.inside import FloorHeightFix, to_axis
from companion.control.leaving import LeavingPhases
from companion.control.estimate import AlignmentFilter, AttitudeHistory, RateEstimator, Schedule, relaxed, schedule
from companion.control.pid import Pid
from companion.control.reacquire import back_off, close_in, how_lost
from companion.control.track import MoveTracker, TrackedMoves, TurnInPlace
from companion.control.search import HEIGHTS, HeightWindow, SearchPattern, StartLine, Station, search_plan
from companion.errors import StateError
from companion.geometry import LevelErrors, skew_rad, target_errors
from companion.vision.observation import WindowObservation
from vehicles.base import HOVER, BodyVelocity, Telemetry

log = logging.getLogger(__name__)


@dataclass
class PassageController(LeavingPhases, TrackedMoves):
    config: MissionConfig
    settings: ControllerSettings = field(default_factory=ControllerSettings)

    def __post_init__(self) -> None:
        lim, g = self.config.limits, self.config.gains
        self.pid_y = Pid(g.y, lim.max_lateral_m_s)
        self.pid_z = Pid(g.z, lim.max_vertical_m_s)
        self.pid_yaw = Pid(g.yaw, lim.max_yaw_rate_rad_s)
        self.phase = Phase.TAKEOFF
        self.phase_started_s: float | None = None
        self.mission_started_s: float | None = None
        self.outside_started_s: float | None = None
        self.outcome: Outcome | None = None
        self.pending: Action | None = None
        self.phase_log: list[tuple[Phase, float]] = []
        self.info = TickInfo(Phase.TAKEOFF)
        self.rates = RateEstimator()
        self.attitude = AttitudeHistory()
        self._frame_time_s: float | None = None
        self._seen_from: tuple[tuple[float, float, float], float] = ((0.0, 0.0, 0.0), 0.0)
        self.filter = AlignmentFilter()
        self.entry = EntryPath()
        self.heights: HeightWindow | None = None
        self.search_heights: HeightWindow | None = None  # the search plan's (lower) window
        self.start_line: StartLine | None = None
        self.search: SearchPattern | None = None
        self.station: Station | None = None
        self.reacquired = 0
        self._aligning_before_s = 0.0  # ALIGN's earlier stints on the entrance it re-acquired (patience)
        self.closed_in_m = 0.0
        self._advanced = False  # this search has made its advance (toward the glimpses' estimate)
        self.outliers = 0
        self._lost_since: float | None = None
        self._last_command = HOVER
        self._last_side = 0
        self._last_seen_px: tuple[float, float] | None = None
        self._confirmed = False
        self._waiting_confirmation = False
        self._blind = False
        self._tracker: MoveTracker | None = None  # the move ENTER or EXIT flies itself, while it is flown
        self._tracker_heading = 0.0
        self._turner: TurnInPlace | None = None  # TURN's, while it is flown
        self._squared_up = False
        self._exit: tuple[float, float, float] | None = None
        self._exit_heading: float | None = None
        self._inside_since: float | None = None
        self._why_retrace = ""
        self._final_action_sent = False
        self.height_fix = FloorHeightFix()

    # -- public --------------------------------------------------------------------------------------
    @property
    def finished(self) -> bool:
        return self.outcome is not None and self.pending is None and self._final_action_sent

    @property
    def vision(self) -> str:
        """Which perception the current phase needs: ``entrance`` (Part 1), ``exit`` (Part 2) or ``none``."""
        if self.phase in (Phase.SEARCH, Phase.ALIGN) or (self.phase is Phase.ENTER and not self._blind):
            return "entrance"
        if self.phase is Phase.ALIGN_EXIT:
            return "exit"
        return "none"

    @property
    def schedule(self) -> Schedule:
        """Gains and thresholds for the frame rate and latency measured so far."""
        g, th, win = self.config.gains, self.config.thresholds, self.config.window
        px_per_rad = self.config.camera.fy * win.height_m * win.width_m / th.enter_depth_m ** 2
        return schedule(self.rates.period_s, self.rates.latency_s, g.y.kp, g.z.kp, g.yaw.kp * px_per_rad,
                        self.settings.depth_gain_per_s, self.settings.gain_boost)

    def step(self, obs: WindowObservation | None, telemetry: Telemetry, time_s: float,
             frame_time_s: float | None = None) -> Decision:
        """Decide what to do at ``time_s`` given the newest observation (None: entrance not seen) made on
        a frame exposed at ``frame_time_s`` (for the rate and latency schedule)."""
        if self.pending is not None:
            raise StateError(f"step() called while {self.pending} is pending: report it first")
        if self.mission_started_s is None:
            self.mission_started_s = time_s
            self._enter(Phase.TAKEOFF, time_s)
        if self.phase in (Phase.TURN, Phase.ALIGN_EXIT, Phase.RETRACE):
            self.height_fix.update(telemetry, self.entry, self.config.box, self.settings)
        self.attitude.add_pose(telemetry)
        self._frame_time_s = frame_time_s
        if frame_time_s is not None:
            self.rates.add(frame_time_s, time_s)
        if self.outcome is None and time_s - self.mission_started_s > self.config.timeouts.mission_s:
            self._fail(f"mission took longer than timeouts.mission_s = {self.config.timeouts.mission_s} s",
                       time_s, telemetry)
        elif self.outcome is None and self._phase_timed_out(time_s):
            self._fail(f"{self.phase.value} took longer than its timeout", time_s, telemetry)
        elif self.outcome is None and self.phase in (Phase.SEARCH, Phase.ALIGN) and self.outside_started_s \
                is not None and time_s - self.outside_started_s > self.config.timeouts.outside_s:  # re-acquired or not
            self._fail(f"entrance not reached in timeouts.outside_s = {self.config.timeouts.outside_s:g} s "
                       f"outside ({self.reacquired} re-acquisitions)", time_s, telemetry)
        handler = {
            Phase.TAKEOFF: self._takeoff,
            Phase.SEARCH: self._search,
            Phase.ALIGN: self._align,
            Phase.ENTER: self._enter_box,
            Phase.TURN: self._turn,
            Phase.ALIGN_EXIT: self._align_exit,
            Phase.EXIT: self._exit_box,
            Phase.RETRACE: self._retrace,
            Phase.LAND: self._land,
            Phase.HOLD: self._hold,
        }[self.phase]
        decision = handler(obs, telemetry, time_s)
        if isinstance(decision, Velocity):
            self._last_command = decision.command
        else:
            self.pending = decision
            self.rates.forget_gap()
        return decision

    def record_telemetry(self, rows: Iterable[Telemetry]) -> None:
        """Telemetry between two steps (a backend's history, oldest first): kept, with the telemetry
        :meth:`step` gets, for the attitude and position a frame was exposed at (:meth:`exposure_pose`)."""
        for tel in rows:
            self.attitude.add_pose(tel)

    def exposure_pose(self, frame_time_s: float, telemetry: Telemetry) -> Telemetry:
        """``telemetry`` with the attitude and odometry position the vehicle had at ``frame_time_s`` (the
        frame's exposure, 50-250 ms before the telemetry of now), interpolated in the history of the
        telemetry the controller was given and ``telemetry`` (read as its newest row, not added: :meth:`step`
        records the telemetry it decides on); ``telemetry`` itself when that time is not covered."""
        return self.attitude.pose_at(frame_time_s, telemetry)

    def corrected(self, telemetry: Telemetry) -> Telemetry:
        """``telemetry`` with the odometry's height corrected by the box's floor
        (:class:`companion.control.inside.FloorHeightFix`): what the retrace is planned and flown on, and
        what the exit is predicted from (the odometry's vertical drift since the entrance was last seen put
        the prediction 25-54 px above the opening after the half turn on SITL flights), and what the half
        turn and the hold while the exit is not seen hold on.  The approach to the exit keeps the odometry:
        it moves on the exit's observations."""
        return self.height_fix.corrected(telemetry)

    def seen_from(self, telemetry: Telemetry, vision: str) -> Telemetry:
        """The pose a frame of the ``vision`` mode is looked at from: :meth:`corrected` for the exit (its
        prediction), ``telemetry`` itself for the entrance."""
        return self.corrected(telemetry) if vision == "exit" else telemetry

    def action_done(self, time_s: float) -> None:
        """The pending action finished."""
        action, self.pending = self.pending, None
        if action is None:
            raise StateError("action_done() without a pending action")
        if isinstance(action, (Land, Hold)):
            return
        if self.phase is Phase.TAKEOFF:
            self.outside_started_s = time_s
            self._enter(Phase.SEARCH, time_s)
        elif self.phase in (Phase.ALIGN, Phase.SEARCH):  # a back-off or an advance finished: search (again)
            self._enter(Phase.SEARCH, time_s)

    def action_failed(self, time_s: float, error: BaseException) -> None:
        """The pending action raised; the controller lands (or gives up if landing itself failed)."""
        action, self.pending = self.pending, None
        if isinstance(action, Land):
            self.outcome = self.outcome if self.outcome and not self.outcome.success else Outcome(
                False, f"landing failed: {error}")
            self._final_action_sent = True
            return
        self._fail(f"{type(action).__name__} failed: {error}", time_s, None)

    def abort(self, reason: str, time_s: float) -> None:
        """End the mission now (operator, cancellation, vehicle error outside an action): land."""
        self.pending = None
        self._fail(reason, time_s, None)

    def stopped(self) -> None:
        """The caller has brought the vehicle to a stop on its own (hold and land after an abort)."""
        self.pending = None
        self._final_action_sent = True

    # -- outside ---------------------------------------------------------------------------------------
    def _takeoff(self, obs, tel, t) -> Decision:
        return Takeoff()

    def _search(self, obs, tel, t) -> Decision:
        s = self.settings
        if self.heights is None:  # the first tick after take-off: the start height bounds the search
            start_h = tel.height_m if tel.height_m is not None else -tel.position_ned_m[2]
            self.heights = HeightWindow.around(start_h, s.floor_margin_m, s.search_below_start_m,
                                               s.search_above_start_m)
            self.search_heights = HeightWindow.around(start_h, s.floor_margin_m, s.search_plan_below_start_m,
                                                      s.search_above_start_m)
            self.start_line = StartLine.at(tel, s.back_off_behind_start_m)
        if obs is not None:
            if not self._same_entrance(obs, tel):
                self._aligning_before_s = 0.0  # another opening (or the first): patience starts afresh
            self._enter(Phase.ALIGN, t)
            return self._align(obs, tel, t)
        self.info = TickInfo(Phase.SEARCH)
        if self.station is None:  # where this search began: held while it looks (a back-off or advance moves it)
            self.station = Station.at(tel, s.search_station_gain_per_s, s.search_station_max_m_s,
                                      s.search_station_slack_m)
        if t - self.phase_started_s < s.search_hold_s:
            f, r = self.station.velocity(tel)
            return Velocity(BodyVelocity(f, r, self.heights.guard(0.0, tel.height_m)))
        if self.search is None:
            bearing = 0.0  # the start's prior: the box is ahead of the start line
            if self.entry.centre is not None:
                c, p = self.entry.centre, tel.position_ned_m
                bearing = math.atan2(c[1] - p[1], c[0] - p[0])
            plan = search_plan(tel.yaw_rad, tel.height_m, self.search_heights, bearing, self._last_side)
            dwell = max(s.search_dwell_s, 3.0 * self.rates.period_s + self.rates.latency_s)
            self.search = SearchPattern(plan, self.search_heights, s.search_yaw_rate_rad_s, s.search_vertical_m_s,
                                        dwell, self.station)
            log.info("searching: %d targets from bearing %.0f deg, last seen side %+d",
                     len(plan), math.degrees(bearing), self._last_side)
        if self.search.done:
            self._fail("entrance not found: searched every bearing and height of the search pattern", t, tel)
            return self._land(obs, tel, t)
        target = self.search.target
        if not self._advanced and self.entry.centre is not None and target is not None and target.stage >= HEIGHTS:
            self._advanced = True  # once a search: swept without a sighting, look again from nearer the estimate
            move = close_in(self.entry.centre, tel, self.heights, s, self.closed_in_m)
            if move is not None:
                self.closed_in_m += move[1]
                log.warning("searched without a sighting: advancing %.2f m toward the entrance's estimate "
                            "(%.2f of %.2f m)", move[1], self.closed_in_m, s.close_in_budget_m)
                return Move(*move[0], s.close_in_speed_m_s)
        return Velocity(self.search.command(tel, t))

    def _level_errors(self, obs: WindowObservation, tel: Telemetry):
        """The observation's level-frame errors from the pose its frame was exposed at (``_seen_from``)."""
        pose = tel if self._frame_time_s is None else self.attitude.pose_at(self._frame_time_s, tel)
        self._seen_from = (pose.position_ned_m, pose.yaw_rad)
        cfg = self.config
        return target_errors(obs.center_px, obs.depth_m, cfg.camera, pose.roll_rad, pose.pitch_rad, mount=cfg.camera_mount)

    def _same_entrance(self, obs: WindowObservation, tel: Telemetry) -> bool:
        """A detection the search found where the entrance ALIGN lost is estimated to be (a re-acquisition:
        its patience goes on, see :meth:`_patience_s`); False while no place is known."""
        if self.entry.centre is None:
            return False
        e = self._level_errors(obs, tel)
        return self.entry.explains(*self._seen_from, (e.forward_m, e.right_m, e.down_m), self.settings.entrance_gate_m)

    def _patience_s(self, t: float) -> float:
        """How long ALIGN has tried on this entrance: this stint and the earlier ones it re-acquired the same
        entrance after (at 3 fps with glimpses each stint is a few seconds: relaxed()'s limits were never
        reached while the phase time counted alone)."""
        return self._aligning_before_s + t - self.phase_started_s

    def _errors_now(self, e: LevelErrors, tel: Telemetry) -> LevelErrors:
        """The errors ``e`` (level frame, from the pose the frame was exposed at: ``_seen_from``) as seen from
        the vehicle's pose of now (``tel``): the target placed in the odometry frame from the exposure pose,
        then measured from where the vehicle is.  The frame is a latency old (100-450 ms); what the vehicle
        flew meanwhile is in the odometry to the centimetre, so the loops act on the error of now and the
        video's latency stays out of them (a loop on the stale error swung +-10 cm with a 4 s period at
        400 ms of latency until ALIGN_EXIT timed out)."""
        position, yaw = self._seen_from
        dx, dy = rot_z2(yaw, e.forward_m, e.right_m)
        target = (position[0] + dx, position[1] + dy, position[2] + e.down_m)
        f, r, d = level_delta(target, tel.position_ned_m, tel.yaw_rad)
        return LevelErrors(forward_m=f, right_m=r, down_m=d)

    def _observe(self, obs: WindowObservation, tel: Telemetry, t: float, axis_rad: float | None = None):
        """Errors of one observation through the filter, the scheduled PIDs and the entrance estimate:
        (errors from the exposure pose, the same errors from now (:meth:`_errors_now`), depth from now, the
        filtered errors, the schedule); None when the observation disagrees with the track (a lone false
        detection: treated as unseen).  The filter gets the errors from now.  With ``axis_rad`` the filtered
        lateral error is measured across that heading, not the vehicle's."""
        sched = self.schedule
        e = self._level_errors(obs, tel)  # from the pose the frame was exposed at
        now = self._errors_now(e, tel)
        depth = obs.depth_m + (now.forward_m - e.forward_m)  # the range closed (or opened) since the exposure
        y = now.right_m if axis_rad is None else to_axis(now.forward_m, now.right_m, tel.yaw_rad, axis_rad)[1]
        if not self.filter.plausible(y, now.down_m, depth, t) or not self._where_it_was(e):
            self.outliers += 1
            return None
        f = self.filter.update(y, now.down_m, obs.yaw_error_px, depth, t, sched.filter_tau_s)
        g, ki_min = self.config.gains, self.settings.min_integral_ratio_per_s
        for pid, base, k in ((self.pid_y, g.y, sched.gain_scale_y), (self.pid_z, g.z, sched.gain_scale_z)):
            pid.gains = PidGains(base.kp * k, max(base.ki * k, ki_min * base.kp * k), base.kd * k)
            pid.derivative_tau_s = sched.derivative_tau_s
        k = sched.gain_scale_yaw
        self.pid_yaw.gains = PidGains(g.yaw.kp * k, g.yaw.ki * k, g.yaw.kd * k)
        self.pid_yaw.derivative_tau_s = sched.derivative_tau_s
        self._note_verdict(obs)
        self._last_seen_px = obs.center_px
        self._last_side = 1 if obs.center_px[0] > self.config.camera.cx else -1
        self._lost_since = None
        return e, now, depth, f, sched

    def _note_verdict(self, obs: WindowObservation) -> None:
        """The confirmer's verdict (``extra["confirmed"]``, ``["contradicted"]``): confirmed once latches (the
        confirmer lets go while an aligned vehicle hovers: no motion, no proof), contradicted clears it."""
        if obs.extra.get("contradicted"):
            self._confirmed = False
        elif obs.extra.get("confirmed"):
            self._confirmed = True

    def _committable(self, obs: WindowObservation) -> bool:
        """ALIGN commits to ENTER only on an entrance the confirmer has confirmed (it stayed put in the
        odometry frame while the vehicle moved); an observation with no verdict (no confirmer ran) is not
        held back."""
        return self._confirmed or not self.settings.commit_confirmed_only or "confirmed" not in obs.extra

    def _sight(self, e, t: float) -> None:
        """The entrance seen at level-frame errors ``e`` from the pose the frame was exposed at."""
        position, yaw = self._seen_from
        self.entry.sight(position, yaw, (e.forward_m, e.right_m, e.down_m), t)

    def _where_it_was(self, e) -> bool:
        """Once the entrance's place is known from enough sightings, a detection far from it (a poster on a
        wall) is not the entrance, however often it is seen (:meth:`.entry.EntryPath.explains`)."""
        return self.entry.sightings < self.settings.entrance_fix_sightings or self.entry.explains(
            *self._seen_from, (e.forward_m, e.right_m, e.down_m), self.settings.entrance_gate_m)

    def _align(self, obs, tel, t) -> Decision:
        th, s = self.config.thresholds, self.settings
        if obs is None:
            lost = self._lost(t)
            if lost >= max(s.lost_back_off_after_s, 2.0 * self.schedule.lost_grace_s):
                if self.reacquired >= s.max_reacquire:
                    self._fail(f"entrance lost during alignment {self.reacquired + 1} times", t, tel)
                    return self._land(obs, tel, t)
                self.reacquired += 1
                return self._reacquire(lost, tel, t)
            return Velocity(self._coast(lost, tel))
        seen = self._observe(obs, tel, t)
        if seen is None:  # disagrees with the track: not the entrance, the lost timer runs on (as ALIGN_EXIT)
            return self._align(None, tel, t)
        e, now, d, f, sched = seen
        self._sight(e, t)
        y, z, psi = now.right_m, now.down_m, obs.yaw_error_px
        vx = approach_speed(f.depth_m, (th.d_t1_m, th.d_t2_m), abs(f.y_m), abs(f.z_m), sched.approach_gain_per_s,
                            self.config.limits.forward_speed_m_s, s)
        if th.d_t1_m < f.depth_m and self.filter.lined_up((th.y_t_m, th.z_t_m, th.psi_t_px), sched, 1.5):
            # lined up: keep coming at a walking pace and decide in the band without stopping
            vx = max(vx, s.through_band_m_s)
        wz = self.pid_yaw.update(psi, t)
        # Yawing by w turns the line of sight by -w: sliding sideways by -w D keeps the entrance in place
        # (the vehicle orbits the entrance centre); the vertical servo never goes under the floor margin.
        vy = self.pid_y.update(y, t) - s.orbit_feedforward * wz * d
        cmd = BodyVelocity(vx, vy, self._floor_guard(self.pid_z.update(z, t), tel), wz)
        lim, band = relaxed((th.y_t_m, th.z_t_m, th.psi_t_px), (th.d_t1_m, th.d_t2_m), self._patience_s(t),
                            s.align_patience_s, s.align_relax_s, s.align_relax_max)  # patience: see relaxed()
        aligned = self.filter.aligned(t, lim, band, sched)
        if aligned and not self._committable(obs):
            # aligned on an entrance not (yet) confirmed: keep aligning; coming on through the band (and
            # backing out of it) is the motion the confirmer needs
            if not self._waiting_confirmation:
                log.info("aligned on an unconfirmed entrance at t=%.2f s: not entering yet", t)
            self._waiting_confirmation = True
            aligned = False
        self.info = TickInfo(Phase.ALIGN, y, z, psi, d, aligned)
        if aligned:
            # the row of the decision carries the filtered errors it was made on
            info = TickInfo(Phase.ALIGN, f.y_m, f.z_m, f.psi_px, f.depth_m, True)
            self.entry.begin(tel.position_ned_m)
            self._enter(Phase.ENTER, t)
            decision = self._enter_box(obs, tel, t)
            self.info = info
            return decision
        return Velocity(self._limit(cmd))

    def _reacquire(self, lost_s: float, tel: Telemetry, t: float) -> Decision:
        """The entrance lost for the back-off time in ALIGN: close in on it when it was lost far away, back
        off when it left the view near, search from here when it was missed or no move is left
        (:mod:`companion.control.reacquire`)."""
        s, centre = self.settings, self.entry.centre
        depth = self.filter.value.depth_m
        if depth is None and centre is not None:  # the track dropped by detections elsewhere: the estimate's range
            depth = math.dist(centre[:2], tel.position_ned_m[:2])
        how = how_lost(depth, self._last_seen_px, self.entry, self.config.camera,
                       self.config.thresholds.d_t1_m, s)
        if how == "far" and centre is not None:
            move = close_in(centre, tel, self.heights, s, self.closed_in_m)
            if move is not None:
                self.closed_in_m += move[1]
                log.warning("entrance lost for %.1f s far away: closing in %.2f m toward it (%.2f of %.2f m)",
                            lost_s, move[1], self.closed_in_m, s.close_in_budget_m)
                return Move(*move[0], s.close_in_speed_m_s)
        elif how == "near" and (back := back_off(tel, self.heights, self.start_line, s)) is not None:
            log.warning("entrance lost for %.1f s near: backing off %.2f m and searching again", lost_s, -back[0])
            return Move(*back, self.config.limits.move_speed_m_s)
        log.warning("entrance lost for %.1f s (%s), no move to make: searching from here", lost_s, how)
        self._enter(Phase.SEARCH, t)
        return Velocity(HOVER)

    # -- into the box ----------------------------------------------------------------------------------
    def _turn_point_m(self) -> float:
        """Distance past the entrance plane to turn at: the middle of the box's free depth."""
        b, r = self.config.box, self.config.airframe.radius_m
        lo, hi = b.wall_thickness_m + r, b.depth_m - b.wall_thickness_m - r
        return min(self.config.thresholds.exit_depth_m, 0.5 * (lo + hi))

    def _enter_box(self, obs, tel, t) -> Decision:
        s = self.settings
        if obs is not None and obs.extra.get("contradicted"):
            # the confirmer places this detection away from the entrance it tracked: not steered on (a
            # frame without the entrance); the blind move goes on the estimate ALIGN committed to
            obs = None
        if not self._blind and obs is not None and obs.depth_m > s.enter_blind_depth_m:
            seen = self._observe(obs, tel, t)
            if seen is None:
                return Velocity(self._coast(0.0, tel))
            e, now, d, f, _ = seen
            self._sight(e, t)
            off = max(abs(f.y_m), abs(f.z_m))  # pushed off the line: slow down, stop, correct
            vx = s.enter_speed_m_s * min(1.0, max(0.0, 2.0 - 2.0 * off / s.enter_stop_off_m))
            self.info = TickInfo(Phase.ENTER, now.right_m, now.down_m, obs.yaw_error_px, d)
            # Keep squaring up while closing in (the trapezoid grows more sensitive as D shrinks), orbiting
            # the entrance centre so that the line of sight stays put: the vehicle arrives on the box's axis.
            wz = self.pid_yaw.update(obs.yaw_error_px, t)
            vy = self.pid_y.update(now.right_m, t) - s.orbit_feedforward * wz * d
            cmd = BodyVelocity(vx, vy, self._floor_guard(self.pid_z.update(now.down_m, t), tel), wz)
            return Velocity(self._limit(cmd))
        if not self._blind and obs is None and self._lost(t) < self.schedule.lost_grace_s:
            # a frame or two without the entrance: straight on at the servo's pace, no correction replayed
            # without feedback (a lateral command held for the grace time carried the vehicle 4 cm aside)
            return Velocity(BodyVelocity(max(0.0, self._last_command.forward_m_s)))
        if not self._blind:
            self._blind = True
            f = self.filter.value
            w = self.config.window
            if f.psi_px is not None and f.depth_m is not None and abs(skew_rad(
                    f.psi_px, f.depth_m, self.config.camera.fy, w.width_m, w.height_m)) <= s.squared_up_rad:
                # squared up by the orbit: the heading is the entrance normal, the better line into the box
                # than the bearing ALIGN set off on (the paper's psi_t of 6 px leaves 14-17 deg at 1.6 m; near,
                # 6 px are 2-2.5 deg and may stay: the bearing's line then ran 14 deg across the box, rig-24-1)
                self.entry.axis_rad = tel.yaw_rad
            # along the entry line to the turning point, held on it, briskly (the odometry drifts with time,
            # not distance); held short of the opening while pushed off the line by more than half the
            # clearance (a gust pushed rig-24-86 from 9 to 14 cm off in the last 0.5 m, onto the edge)
            turn_at = self._turn_point_m()
            self._track(self.entry.point(-1.0), self.entry.point(turn_at), s.enter_move_speed_m_s, tel,
                        self._hold_back_m(0.5, 0.75), turn_at + self.config.airframe.radius_m)
        command = self._tracked(tel, t)
        if command is None:
            self._enter(Phase.TURN, t)
            return self._turn(obs, tel, t)
        if self.phase is not Phase.ENTER:  # stalled: failed
            return command
        _, lateral, vertical = self.entry.along_and_off(tel.position_ned_m)
        self.info = TickInfo(Phase.ENTER, lateral, vertical)  # off the entry line
        return command

    # -- the end ---------------------------------------------------------------------------------------
    def _land(self, obs, tel, t) -> Decision:
        if self._final_action_sent:
            return Velocity(HOVER)
        self._final_action_sent = True
        return Land()

    def _hold(self, obs, tel, t) -> Decision:
        if self._final_action_sent:
            return Velocity(HOVER)
        self._final_action_sent = True
        return Hold()

    # -- helpers -------------------------------------------------------------------------------------
    def _enter(self, phase: Phase, t: float) -> None:
        if phase is not self.phase or self.phase_started_s is None:
            log.info("phase %s -> %s at t=%.2f s", self.phase.value, phase.value, t)
        if self.phase is Phase.ALIGN and self.phase_started_s is not None:
            self._aligning_before_s += t - self.phase_started_s
        self.phase = phase
        self.phase_started_s = t
        self.phase_log.append((phase, t))
        self.info = TickInfo(phase)
        self.filter.reset()
        self._confirmed = self._confirmed and phase is not Phase.SEARCH  # another object may be found next
        self.search = None
        self.station = None
        self._advanced = False
        self._lost_since = None
        self._last_command = HOVER  # never replay a command of another phase
        for pid in (self.pid_y, self.pid_z, self.pid_yaw):
            pid.reset()

    def _fail(self, reason: str, t: float, tel: Telemetry | None) -> None:
        """A failure: inside the box, after the turn, retrace the entry path when it is safe; else land."""
        if tel is not None and self.phase in (Phase.TURN, Phase.ALIGN_EXIT) and self.outcome is None \
                and self._plan_retrace(reason, t, tel):
            return
        if self.phase in (Phase.TURN, Phase.ALIGN_EXIT) and tel is not None:
            reason = f"{reason}; {self._why_retrace}"
        if self.outcome is None or self.outcome.success:
            self.outcome = Outcome(False, reason)
        log.error("mission failed in %s: %s -> landing", self.phase.value, reason)
        if self.phase not in (Phase.LAND, Phase.HOLD):
            self._enter(Phase.LAND, t)

    def _phase_timed_out(self, t: float) -> bool:
        to = self.config.timeouts
        limit = {Phase.TAKEOFF: to.takeoff_s, Phase.SEARCH: to.search_s, Phase.ALIGN: to.align_s,
                 Phase.ENTER: to.enter_s, Phase.TURN: to.turn_s, Phase.ALIGN_EXIT: to.align_exit_s,
                 Phase.EXIT: to.exit_s, Phase.RETRACE: to.retrace_s}.get(self.phase)
        if self.phase is Phase.SEARCH and self.search is not None and self.search.flying_heights:
            return False  # its height steps are flown whatever the vehicle's pace (outside_s bounds them)
        return limit is not None and t - self.phase_started_s > limit

    def _lost(self, t: float) -> float:
        if self._lost_since is None:
            self._lost_since = t
        lost = t - self._lost_since
        self.info = TickInfo(self.phase, lost_s=lost)
        return lost

    def _coast(self, lost_s: float, tel: Telemetry, inside: bool = False) -> BodyVelocity:
        return coast(self._last_command, lost_s < self.config.timeouts.lost_hold_after_s,
                     None if inside else self.heights, tel.height_m)

    def _floor_guard(self, down_m_s: float, tel: Telemetry) -> float:  # outside: never under the floor margin
        return down_m_s if self.heights is None else self.heights.guard_floor(down_m_s, tel.height_m)

    def _limit(self, cmd: BodyVelocity) -> BodyVelocity:
        lim = self.config.limits
        return cmd.clamped(max(lim.forward_speed_m_s, lim.max_lateral_m_s), lim.max_vertical_m_s, lim.max_yaw_rate_rad_s)
