"""The passage's way out, from inside the box: ALIGN_EXIT, EXIT and RETRACE, a part of
:class:`companion.control.passage.PassageController` (its mixin: the same state, the same pure steps).

* ALIGN_EXIT (Part 2, Eq. 15): PID on Y_e, Z_e from the homography estimate, depth into (D_t3, D_t4);
  no visual yaw control inside the box (as the paper), but the heading held on the exit heading (the
  entry heading turned round, by odometry) and Y_e measured across that axis, not across the heading: a
  vehicle the in-place search left yawed 15 deg would otherwise centre the opening in its view, 0.8 m x
  sin 15 deg = 20 cm off the axis, at the side wall (random-3-43).  ALIGN's patience.  Exit not seen:
  hold on the entry line where the exit is all in view (backing to the middle of the band, or farther where
  this camera has all of the opening in view only from farther, :func:`.inside.exit_in_view_m`), then
  search in place (a small yaw swing about the exit heading), then RETRACE.
* EXIT: out through the centre along the exit axis, to ``exit_clearance_m`` beyond the entrance plane, by
  odometry, flown by the controller and held on that line (:mod:`.track`).
* RETRACE (:mod:`companion.control.entry`): square up to the entry line, then out along it by odometry
  (the height corrected by the box's floor, :mod:`.inside`), unless the odometry may have drifted more
  than the opening's clearance: then (only then) land inside.
"""

from __future__ import annotations

import logging
import math
from dataclasses import replace
from typing import TYPE_CHECKING

from companion.control.approach import approach_speed
from companion.control.decisions import Decision, Outcome, Phase, TickInfo, Velocity
from companion.control.entry import rot_z2
from companion.control.estimate import relaxed
from companion.control.inside import deepest_hold_m, exit_view_m, from_axis, hold_on_line, odometry_drift_m, to_axis
from vehicles.base import BodyVelocity, Telemetry

if TYPE_CHECKING:
    from companion.control.passage import PassageController

log = logging.getLogger(__name__)


class LeavingPhases:
    """ALIGN_EXIT, EXIT and RETRACE of :class:`companion.control.passage.PassageController`."""

    def _hold_inside(self: "PassageController", tel: Telemetry, yaw_rate_rad_s: float = 0.0) -> BodyVelocity:
        """Hold on the entry line where the exit is all in view (:func:`.inside.exit_view_m`): holding where
        the vehicle happened to be let it drift along the line toward the exit, 0.6 -> 0.3 m by odometry in 5 s in a
        tuning world with a 9 fps camera and 220 ms latency (hard-11-21), the opening ever larger in view.
        At the height the box's floor gives (:meth:`corrected`): held on the odometry's, rig-26-28's vehicle
        sank 9-12 cm below the line with its odometry, the opening's top out of view, and never saw it.  As far
        back as this camera needs (:func:`.inside.exit_in_view_m`): rig-31-0's, narrower than the paper's and
        tilted down 7.5 deg, had the top of its 52 cm opening out of view at the band's middle, never saw all
        of it, captured no reference, and retraced onto the box's edge; from 0.99 m it left by the exit."""
        c = self.config
        return hold_on_line(self.entry, self.corrected(tel), c.box, c.airframe, self.settings, yaw_rate_rad_s,
                            exit_view_m(c.box, c.airframe, c.thresholds, c.camera_mount, c.camera, c.window))

    def _backing_limit_m_s(self: "PassageController", tel: Telemetry) -> float:
        """How fast the vehicle may back away from the exit: P on what is left to the deepest hold point (the
        back wall's margin, :func:`.inside.deepest_hold_m`) by the odometry (rig-26-42 backed from 0.57 m
        at 0.46 m/s, lost the exit, coasted on backwards and touched the back wall); unlimited with no
        entry line."""
        if self.entry.centre is None or self.entry.axis_rad is None:
            return math.inf
        c = self.config
        along = self.entry.along_and_off(self.corrected(tel).position_ned_m)[0]
        return self.settings.inside_hold_gain_per_s * max(0.0, deepest_hold_m(c.box, c.airframe) - along)

    @property
    def _end_phase(self: "PassageController") -> Phase:
        """Where a flight out of the box ends: LAND or HOLD (``config.end_action``)."""
        return Phase.LAND if self.config.end_action == "land" else Phase.HOLD

    def _out(self: "PassageController", reason: str, exit_by: str, tel: Telemetry, t: float) -> Decision:
        """Out of the box (by ``exit_by``): the mission succeeded, it ends in LAND or HOLD."""
        self.outcome = Outcome(True, reason, exit_by=exit_by)
        self._enter(self._end_phase, t)
        return self._land(None, tel, t) if self.phase is Phase.LAND else self._hold(None, tel, t)

    def _exit_axis(self: "PassageController", tel: Telemetry) -> float:
        """The exit heading (odometry), or the present heading when no turn set one."""
        return tel.yaw_rad if self._exit_heading is None else self._exit_heading

    def _toward_heading(self: "PassageController", err_rad: float) -> float:
        """A yaw rate that turns off a heading error ``err_rad`` (wanted minus present), within the search's
        yaw rate."""
        s = self.settings
        return max(-s.search_yaw_rate_rad_s, min(s.search_yaw_rate_rad_s, 2.0 * err_rad))

    def _align_exit(self: "PassageController", obs, tel, t) -> Decision:
        th, s = self.config.thresholds, self.settings
        axis = self._exit_axis(tel)
        if obs is None:
            lost = self._lost(t)
            if lost >= self.config.timeouts.lost_abort_after_s:
                return self._start_retrace(f"exit not seen for {lost:.1f} s inside the box", t, tel)
            if lost >= s.inside_search_after_s:  # search in place: a small yaw swing about the exit heading
                phase = (lost - s.inside_search_after_s) * s.search_yaw_rate_rad_s / s.inside_search_yaw_rad
                want = axis + s.inside_search_yaw_rad * math.sin(phase)
                return Velocity(self._hold_inside(tel, self._toward_heading(math.remainder(want - tel.yaw_rad,
                                                                                          2.0 * math.pi))))
            if lost >= self.config.timeouts.lost_hold_after_s:
                return Velocity(self._hold_inside(tel))
            coast = self._coast(lost, tel, inside=True)
            return Velocity(replace(coast, forward_m_s=max(coast.forward_m_s, -self._backing_limit_m_s(tel))))
        seen = self._observe(obs, tel, t, axis_rad=axis)
        if seen is None:  # disagrees with the track: not the exit, the lost timer runs on
            return self._align_exit(None, tel, t)
        e, now, d, f, sched = seen
        # The exit is the same opening: each sighting from inside refreshes its place in the odometry frame
        # (the retrace then starts from a fresh fix).
        self._sight(e, t)
        along, y = to_axis(now.forward_m, now.right_m, tel.yaw_rad, axis)  # across the exit axis, from now
        z = now.down_m
        vx = approach_speed(f.depth_m, (th.d_t3_m, th.d_t4_m), abs(f.y_m), abs(f.z_m), sched.approach_gain_per_s,
                            self.config.limits.forward_speed_m_s, s)
        vx = max(vx, -self._backing_limit_m_s(tel))
        fwd, right = from_axis(vx, self.pid_y.update(y, t), tel.yaw_rad, axis)
        heading_err = math.remainder(axis - tel.yaw_rad, 2.0 * math.pi)
        cmd = BodyVelocity(fwd, right, self.pid_z.update(z, t), self._toward_heading(heading_err))
        # the same patience as ALIGN's (see relaxed()): at 5-8 fps the errors dither across 1.5 cm until the
        # phase times out into the retrace; the exit move's clearance is ten times the threshold.  Relaxed up to
        # 3 x (``exit_relax_max``; ALIGN's 2 x): at 2 x four rig flights of 100 at 5-7 fps (rig seed 28) dithered
        # by 2-7 cm through the 45 s and retraced; ALIGN's own cap stays, as an entry 3 cm off instead of 1.4
        # turned longer inside and never saw the exit (dark-7-66)
        lim, band = relaxed((th.y_t_m, th.z_t_m, None), (th.d_t3_m, th.d_t4_m), t - self.phase_started_s,
                            s.align_patience_s, s.align_relax_s, s.exit_relax_max)
        aligned = self.filter.aligned(t, lim, band, sched) and abs(heading_err) <= s.exit_heading_tol_rad
        self.info = TickInfo(Phase.ALIGN_EXIT, y, z, None, d, aligned)
        if aligned:
            self._exit = (along, f.y_m, f.z_m)
            self._enter(Phase.EXIT, t)
            return self._exit_box(obs, tel, t)
        return Velocity(self._limit(cmd))

    def _exit_box(self: "PassageController", obs, tel, t) -> Decision:
        if self._tracker is None:
            # aligned on the exit by Part 2: out through its centre along the exit axis, held on that line, at
            # the exit speed (a straight line needs no slow care), to the clearance beyond the entrance plane
            assert self._exit is not None
            along, across, down = self._exit
            out = self.settings.exit_clearance_m + self.config.airframe.radius_m
            axis = self._exit_axis(tel)
            p = tel.position_ned_m
            n, e = rot_z2(axis, along, across)
            u = (math.cos(axis), math.sin(axis))
            centre = (p[0] + n, p[1] + e, p[2] + down)
            self._track((centre[0] - u[0], centre[1] - u[1], centre[2]),
                        (centre[0] + out * u[0], centre[1] + out * u[1], centre[2]), self.settings.exit_speed_m_s, tel,
                        arrive_left_m=self.settings.exit_clearance_m)  # a stall with the airframe out: out
        command = self._tracked(tel, t)
        if command is None:
            return self._out("passed through the entrance and back out", "exit", tel, t)
        return command

    # -- the way out without the exit in view ------------------------------------------------------------
    def _plan_retrace(self: "PassageController", why: str, t: float, tel: Telemetry) -> bool:
        """Switch to RETRACE when the entry path can be flown back safely; False (nothing changed) if not."""
        tel = self.corrected(tel)
        a = self.config.airframe
        lateral, vertical = self._clearance_m
        drift_lat, drift_vert = odometry_drift_m(self.entry, self.height_fix, self.settings, tel.position_ned_m, t)
        out = self.entry.retrace(self.settings.exit_clearance_m + a.radius_m, lateral, vertical, drift_lat,
                                 drift_vert)
        if out is None:
            self._why_retrace = (f"retracing the entry path is unsafe (odometry drift up to "
                                 f"{drift_lat * 100:.0f} cm sideways, {drift_vert * 100:.0f} cm vertically; "
                                 f"clearance {lateral * 100:.0f} / {vertical * 100:.0f} cm): landing inside")
            return False
        log.warning("%s: leaving by retracing the entry path", why)
        self._why_retrace = why
        self._enter(Phase.RETRACE, t)
        self._turner = self._tracker = None  # whatever TURN or EXIT was flying
        return True

    def _start_retrace(self: "PassageController", why: str, t: float, tel: Telemetry) -> Decision:
        if self._plan_retrace(why, t, tel):
            return self._retrace(None, tel, t)
        self._fail(f"{why}; {self._why_retrace}", t, None)
        return self._land(None, tel, t)

    def _retrace(self: "PassageController", obs, tel, t) -> Decision:
        """Face straight out along the entry line first (the in-place search may have left the vehicle yawed
        15 deg: an airframe crossing the opening at an angle needs more of its width), then out along it to
        the clearance beyond the entrance plane, held on it and held short of the opening while far off it;
        both flown by the controller (:mod:`.track`), on the odometry with the height the box's floor
        gives."""
        tel = self.corrected(tel)
        s, a = self.settings, self.config.airframe
        if not self._squared_up:
            self._squared_up = True
            err = math.remainder(self.entry.axis_rad + math.pi - tel.yaw_rad, 2.0 * math.pi)
            if abs(err) > s.retrace_square_up_rad:
                # pinned short of the entry heading by less than what needs no square-up: squared up
                self._turner = self._turn_in_place(tel.position_ned_m, err, t, s.retrace_square_up_rad)
        if self._turner is not None:
            cmd = self._turner.step(tel.position_ned_m, tel.yaw_rad, tel.velocity_body_m_s, t)
            if self._turner.headway.stalled:
                self._turner = None
                return self._stalled("the square-up turn", t, tel)
            if not self._turner.done:
                return self._turning(cmd)
            self._turner = None
        if self._tracker is None:
            # back onto the line before the opening from a quarter of the clearance off (no wind inside; the
            # odometry here is older than on the way in)
            out = s.exit_clearance_m + a.radius_m
            self._track(self.entry.point(1.0 - out), self.entry.point(-out), self.config.limits.move_speed_m_s,
                        tel, self._hold_back_m(0.25, 0.5), out + a.radius_m, arrive_left_m=s.exit_clearance_m)
        command = self._tracked(tel, t)
        if command is None:
            return self._out(f"passed in and back out by retracing the entry path ({self._why_retrace})",
                             "retrace", tel, t)
        return command
