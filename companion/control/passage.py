"""The passage phase machine: the paper's two flow charts as one pure, time-stepped controller.

TAKEOFF -> SEARCH -> ALIGN -> ENTER -> TURN -> ALIGN_EXIT -> EXIT -> LAND | HOLD

* SEARCH: entrance not in view: hover for ``search_hold_s``, then yaw slowly.
* ALIGN (Part 1, Eq. 10-14): PID on Y_e, Z_e and the yaw error while closing in on the band
  (D_t1, D_t2); the forward speed is the paper's constant C far from the band, slowing in proportion to
  the depth error near it ("align while approaching"), and negative when closer than D_t1 (the entrance
  closer than safe stops forward motion and backs off).  Aligned when D is inside the band and
  |Y_e| < Y_t, |Z_e| < Z_t, |psi_e| < psi_t on ``aligned_frames`` frames in a row.
* ENTER: an odometry move to the waypoint inside the box: through the entrance centre and on until the
  vehicle is ``thresholds.exit_depth_m`` (the middle of (D_t3, D_t4)) past the entrance plane, so that
  after the turn it starts Part 2 in its band.  All distances come from the measured depth and the box
  geometry in the config.
* TURN: turn by pi on odometry to face the exit.  (The heading offset to the entrance normal from
  solvePnP is not added: at 1.6 m, with the vehicle nearly square to the entrance, its two-fold IPPE
  ambiguity makes it wrong by +-5..8 deg about as often as it helps; the trapezoid error is already
  below psi_t when the vehicle enters.)
* ALIGN_EXIT (Part 2, Eq. 15): PID on Y_e, Z_e from the homography estimate, depth into (D_t3, D_t4);
  no yaw control inside the box (as the paper).
* EXIT: an odometry move out through the centre to ``exit_clearance_m`` beyond the entrance plane.
* LAND or HOLD (``config.end_action``).

Failsafes: target lost (keep the last lateral command without forward motion for
``timeouts.lost_hold_after_s``, then hover; after ``timeouts.lost_abort_after_s`` back off and search
again outside, land inside), per-phase and whole-mission timeouts, and vehicle errors: every failure
ends in LAND, never in a vehicle left moving.

The controller is pure: :meth:`PassageController.step` takes (observation, telemetry, time) and returns
what to do; actions (take-off, moves, turns, landing) are executed by the caller, which reports back with
:meth:`PassageController.action_done` or :meth:`PassageController.action_failed`.
"""

from __future__ import annotations

import enum
import logging
import math
from dataclasses import dataclass, field

from companion.config import MissionConfig
from companion.control.pid import Pid
from companion.geometry import target_errors
from companion.vision.observation import WindowObservation
from vehicles.base import HOVER, BodyVelocity, Telemetry

log = logging.getLogger(__name__)


class Phase(str, enum.Enum):
    TAKEOFF = "TAKEOFF"
    SEARCH = "SEARCH"
    ALIGN = "ALIGN"
    ENTER = "ENTER"
    TURN = "TURN"
    ALIGN_EXIT = "ALIGN_EXIT"
    EXIT = "EXIT"
    LAND = "LAND"
    HOLD = "HOLD"


#: Phases in which the vehicle is (or may be) inside the box: a failure there lands.
INSIDE = frozenset({Phase.ENTER, Phase.TURN, Phase.ALIGN_EXIT, Phase.EXIT})


# -- what the controller asks for ------------------------------------------------------------------
@dataclass(frozen=True)
class Velocity:
    """Stream this body-velocity setpoint now."""

    command: BodyVelocity


@dataclass(frozen=True)
class Takeoff:
    height_m: float | None = None


@dataclass(frozen=True)
class Move:
    """Odometry move in the current level frame (forward, right, down), metres."""

    forward_m: float
    right_m: float
    down_m: float
    speed_m_s: float


@dataclass(frozen=True)
class Turn:
    """Turn in place by ``yaw_rad`` (positive clockwise from above)."""

    yaw_rad: float
    rate_rad_s: float


@dataclass(frozen=True)
class Land:
    pass


@dataclass(frozen=True)
class Hold:
    pass


Action = Takeoff | Move | Turn | Land | Hold
Decision = Velocity | Action


@dataclass(frozen=True)
class ControllerSettings:
    """Tuning of the phase machine beyond the paper's thresholds and gains (SI units)."""

    aligned_frames: int = 2
    depth_gain_per_s: float = 1.0
    min_approach_m_s: float = 0.05
    slow_when_off_by_m: float = 0.5
    search_hold_s: float = 1.0
    search_yaw_rate_rad_s: float = math.radians(20.0)
    back_off_m: float = 0.4
    max_reacquire: int = 2
    exit_clearance_m: float = 0.5
    turn_rate_rad_s: float = math.radians(90.0)
    orbit_feedforward: float = 1.0


@dataclass(frozen=True)
class Outcome:
    success: bool
    reason: str


@dataclass(frozen=True)
class TickInfo:
    """What the controller computed in one step, for the flight log."""

    phase: Phase
    y_error_m: float | None = None
    z_error_m: float | None = None
    yaw_error_px: float | None = None
    depth_m: float | None = None
    aligned: bool = False
    lost_s: float = 0.0


@dataclass
class PassageController:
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
        self.outcome: Outcome | None = None
        self.pending: Action | None = None
        self.phase_log: list[tuple[Phase, float]] = []
        self.info = TickInfo(Phase.TAKEOFF)
        self._aligned_count = 0
        self._lost_since: float | None = None
        self._last_command = HOVER
        self._reacquired = 0
        self._entry: tuple[float, float, float] | None = None
        self._exit: tuple[float, float, float] | None = None
        self._final_action_sent = False

    # -- public --------------------------------------------------------------------------------------
    @property
    def finished(self) -> bool:
        return self.outcome is not None and self.pending is None and self._final_action_sent

    @property
    def vision(self) -> str:
        """Which perception the current phase needs: ``entrance`` (Part 1), ``exit`` (Part 2) or ``none``."""
        if self.phase in (Phase.SEARCH, Phase.ALIGN):
            return "entrance"
        if self.phase is Phase.ALIGN_EXIT:
            return "exit"
        return "none"

    def step(self, obs: WindowObservation | None, telemetry: Telemetry, time_s: float) -> Decision:
        """Decide what to do at ``time_s`` given the newest observation (None: entrance not seen)."""
        if self.pending is not None:
            raise RuntimeError(f"step() called while {self.pending} is pending: report it first")
        if self.mission_started_s is None:
            self.mission_started_s = time_s
            self._enter(Phase.TAKEOFF, time_s)
        if self.outcome is None and time_s - self.mission_started_s > self.config.timeouts.mission_s:
            self._fail(f"mission took longer than timeouts.mission_s = {self.config.timeouts.mission_s} s",
                       time_s)
        elif self.outcome is None and self._phase_timed_out(time_s):
            self._fail(f"{self.phase.value} took longer than its timeout", time_s)
        handler = {
            Phase.TAKEOFF: self._takeoff,
            Phase.SEARCH: self._search,
            Phase.ALIGN: self._align,
            Phase.ENTER: self._enter_box,
            Phase.TURN: self._turn,
            Phase.ALIGN_EXIT: self._align_exit,
            Phase.EXIT: self._exit_box,
            Phase.LAND: self._land,
            Phase.HOLD: self._hold,
        }[self.phase]
        decision = handler(obs, telemetry, time_s)
        if isinstance(decision, Velocity):
            self._last_command = decision.command
        else:
            self.pending = decision
        return decision

    def action_done(self, time_s: float) -> None:
        """The pending action finished."""
        action, self.pending = self.pending, None
        if action is None:
            raise RuntimeError("action_done() without a pending action")
        if isinstance(action, (Land, Hold)):
            return
        nxt = {Phase.TAKEOFF: Phase.SEARCH, Phase.ENTER: Phase.TURN, Phase.TURN: Phase.ALIGN_EXIT,
               Phase.EXIT: Phase.LAND if self.config.end_action == "land" else Phase.HOLD}
        if self.phase in nxt:
            if self.phase is Phase.EXIT:
                self.outcome = Outcome(True, "passed through the entrance and back out")
            self._enter(nxt[self.phase], time_s)
        elif self.phase is Phase.ALIGN:  # a back-off move finished: search again
            self._enter(Phase.SEARCH, time_s)

    def action_failed(self, time_s: float, error: BaseException) -> None:
        """The pending action raised; the controller lands (or gives up if landing itself failed)."""
        action, self.pending = self.pending, None
        if isinstance(action, Land):
            self.outcome = self.outcome if self.outcome and not self.outcome.success else Outcome(
                False, f"landing failed: {error}")
            self._final_action_sent = True
            return
        self._fail(f"{type(action).__name__} failed: {error}", time_s)

    def abort(self, reason: str, time_s: float) -> None:
        """End the mission now (operator, cancellation, vehicle error outside an action): land."""
        self.pending = None
        self._fail(reason, time_s)

    def stopped(self) -> None:
        """The caller has brought the vehicle to a stop on its own (hold and land after an abort)."""
        self.pending = None
        self._final_action_sent = True

    # -- phases --------------------------------------------------------------------------------------
    def _takeoff(self, obs, tel, t) -> Decision:
        return Takeoff()

    def _search(self, obs, tel, t) -> Decision:
        if obs is not None:
            self._enter(Phase.ALIGN, t)
            return self._align(obs, tel, t)
        self.info = TickInfo(Phase.SEARCH)
        if t - self.phase_started_s < self.settings.search_hold_s:
            return Velocity(HOVER)
        return Velocity(BodyVelocity(yaw_rate_rad_s=self.settings.search_yaw_rate_rad_s))

    def _align(self, obs, tel, t) -> Decision:
        th = self.config.thresholds
        if obs is None:
            lost = self._lost(t)
            if lost >= self.config.timeouts.lost_abort_after_s:
                if self._reacquired >= self.settings.max_reacquire:
                    self._fail("entrance lost during alignment too often", t)
                    return self._land(obs, tel, t)
                self._reacquired += 1
                log.warning("entrance lost for %.1f s: backing off %.2f m and searching again",
                            lost, self.settings.back_off_m)
                return Move(-self.settings.back_off_m, 0.0, 0.0, self.config.limits.move_speed_m_s)
            return Velocity(self._coast(lost))
        self._lost_since = None
        e = target_errors(obs.center_px, obs.depth_m, self.config.camera, tel.roll_rad, tel.pitch_rad)
        y, z, psi, d = e.right_m, e.down_m, obs.yaw_error_px, obs.depth_m
        vx = self._approach_speed(d, th.d_t1_m, th.d_t2_m, abs(y), abs(z))
        wz = self.pid_yaw.update(psi, t)
        # Yawing by w turns the line of sight by -w: sliding sideways by -w D keeps the entrance where it
        # is in the image, so the yaw and lateral loops stop fighting (the vehicle orbits the entrance
        # centre while it squares up to it).
        vy = self.pid_y.update(y, t) - self.settings.orbit_feedforward * wz * d
        cmd = BodyVelocity(vx, vy, self.pid_z.update(z, t), wz)
        aligned = th.d_t1_m < d < th.d_t2_m and abs(y) < th.y_t_m and abs(z) < th.z_t_m and abs(psi) < th.psi_t_px
        self._aligned_count = self._aligned_count + 1 if aligned else 0
        self.info = TickInfo(Phase.ALIGN, y, z, psi, d, aligned)
        if self._aligned_count >= self.settings.aligned_frames:
            self._entry = (e.forward_m, y, z)
            self._enter(Phase.ENTER, t)
            return self._enter_box(obs, tel, t)
        return Velocity(self._limit(cmd))

    def _enter_box(self, obs, tel, t) -> Decision:
        assert self._entry is not None
        fwd, right, down = self._entry
        inside = self.config.thresholds.exit_depth_m
        return Move(fwd + inside, right, down, self.config.limits.move_speed_m_s)

    def _turn(self, obs, tel, t) -> Decision:
        return Turn(math.pi, self.settings.turn_rate_rad_s)

    def _align_exit(self, obs, tel, t) -> Decision:
        th = self.config.thresholds
        if obs is None:
            lost = self._lost(t)
            if lost >= self.config.timeouts.lost_abort_after_s:
                self._fail(f"exit not seen for {lost:.1f} s inside the box", t)
                return self._land(obs, tel, t)
            return Velocity(self._coast(lost))
        self._lost_since = None
        e = target_errors(obs.center_px, obs.depth_m, self.config.camera, tel.roll_rad, tel.pitch_rad)
        y, z, d = e.right_m, e.down_m, obs.depth_m
        vx = self._approach_speed(d, th.d_t3_m, th.d_t4_m, abs(y), abs(z))
        cmd = BodyVelocity(vx, self.pid_y.update(y, t), self.pid_z.update(z, t), 0.0)
        aligned = th.d_t3_m < d < th.d_t4_m and abs(y) < th.y_t_m and abs(z) < th.z_t_m
        self._aligned_count = self._aligned_count + 1 if aligned else 0
        self.info = TickInfo(Phase.ALIGN_EXIT, y, z, None, d, aligned)
        if self._aligned_count >= self.settings.aligned_frames:
            self._exit = (e.forward_m, y, z)
            self._enter(Phase.EXIT, t)
            return self._exit_box(obs, tel, t)
        return Velocity(self._limit(cmd))

    def _exit_box(self, obs, tel, t) -> Decision:
        assert self._exit is not None
        fwd, right, down = self._exit
        out = self.settings.exit_clearance_m + self.config.airframe.radius_m
        return Move(fwd + out, right, down, self.config.limits.move_speed_m_s)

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
        self.phase = phase
        self.phase_started_s = t
        self.phase_log.append((phase, t))
        self.info = TickInfo(phase)
        self._aligned_count = 0
        self._lost_since = None
        for pid in (self.pid_y, self.pid_z, self.pid_yaw):
            pid.reset()

    def _fail(self, reason: str, t: float) -> None:
        if self.outcome is None or self.outcome.success:
            self.outcome = Outcome(False, reason)
        log.error("mission failed in %s: %s -> landing", self.phase.value, reason)
        if self.phase not in (Phase.LAND, Phase.HOLD):
            self._enter(Phase.LAND, t)

    def _phase_timed_out(self, t: float) -> bool:
        to = self.config.timeouts
        limit = {Phase.TAKEOFF: to.takeoff_s, Phase.SEARCH: to.search_s, Phase.ALIGN: to.align_s,
                 Phase.ENTER: to.enter_s, Phase.TURN: to.turn_s, Phase.ALIGN_EXIT: to.align_exit_s,
                 Phase.EXIT: to.exit_s}.get(self.phase)
        return limit is not None and t - self.phase_started_s > limit

    def _lost(self, t: float) -> float:
        if self._lost_since is None:
            self._lost_since = t
        self._aligned_count = 0
        lost = t - self._lost_since
        self.info = TickInfo(self.phase, lost_s=lost)
        return lost

    def _coast(self, lost_s: float) -> BodyVelocity:
        """During the grace period keep the last lateral/vertical command without going forward; then hover."""
        if lost_s < self.config.timeouts.lost_hold_after_s:
            c = self._last_command
            return BodyVelocity(min(0.0, c.forward_m_s), c.right_m_s, c.down_m_s, 0.0)
        return HOVER

    def _approach_speed(self, d: float, lo: float, hi: float, y_abs: float, z_abs: float) -> float:
        """Forward speed towards the band (lo, hi): C far away, proportional near it, backwards if too close."""
        s = self.settings
        c = self.config.limits.forward_speed_m_s
        mid = 0.5 * (lo + hi)
        if lo < d < hi:
            return 0.0
        v = s.depth_gain_per_s * (d - mid)
        v = math.copysign(min(c, max(s.min_approach_m_s, abs(v))), v)
        if v > 0:  # approach slowly while far off the centre line, so the entrance stays in view
            off = max(y_abs, z_abs) / s.slow_when_off_by_m
            v *= min(1.0, max(0.25, 1.0 - off))
        return v

    def _limit(self, cmd: BodyVelocity) -> BodyVelocity:
        lim = self.config.limits
        return cmd.clamped(max(lim.forward_speed_m_s, lim.max_lateral_m_s), lim.max_vertical_m_s,
                           lim.max_yaw_rate_rad_s)
