"""The phase machine on scripted observations: every transition and every failsafe."""

import math
from dataclasses import replace

import pytest

from companion.config import MissionConfig
from companion.control.entry import rot_z2
from companion.control.track import TrackGains, track
from companion.control.passage import Hold, Land, Move, PassageController, Phase, Takeoff, Velocity
from tests.scripted import observation, telemetry
from vehicles.base import HOVER

#: the tracked moves' P back onto their line, and the most it commands
CROSS_GAIN_PER_S, CROSS_MAX_M_S = TrackGains(1.0).cross_gain_per_s, TrackGains(1.0).cross_max_m_s

CFG = MissionConfig()
TEL = telemetry(0.0)


def started(phase: Phase = Phase.SEARCH, t: float = 0.0) -> PassageController:
    """A controller that has taken off (and, for later phases, been walked to ``phase``)."""
    c = PassageController(CFG)
    assert isinstance(c.step(None, TEL, t), Takeoff)
    c.action_done(t + 2.0)
    assert c.phase is Phase.SEARCH
    if phase is Phase.SEARCH:
        return c
    c.step(observation(3.0), TEL, t + 2.1)
    assert c.phase is Phase.ALIGN
    if phase is Phase.ALIGN:
        return c
    raise AssertionError(phase)


def test_takeoff_then_search_holds_then_looks_ahead_then_sweeps():
    c = started()
    assert c.vision == "entrance"
    assert c.step(None, TEL, 2.2).command == HOVER  # hold first
    # Facing the start's prior (bearing 0) already: dwell there, then swing to the first side at 30 deg/s.
    assert c.step(None, TEL, 2.6).command.yaw_rate_rad_s == 0.0
    d = c.step(None, TEL, 3.5)
    assert isinstance(d, Velocity)
    assert d.command.yaw_rate_rad_s == pytest.approx(math.radians(30))
    assert d.command.forward_m_s == 0.0


def test_search_times_out_into_landing():
    c = started()
    d = c.step(None, TEL, 2.0 + CFG.timeouts.search_s + 0.1)
    assert isinstance(d, Land) and c.phase is Phase.LAND
    assert c.outcome.success is False and "SEARCH took longer" in c.outcome.reason
    c.action_done(40.0)
    assert c.finished


def test_align_far_away_flies_at_c_and_corrects_towards_the_target():
    c = started(Phase.SEARCH)
    # The first sight of the entrance switches to ALIGN and is the PIDs' first sample (P term only).
    d = c.step(observation(3.0, right_m=0.1, down_m=-0.05, yaw_rad=math.radians(10)), TEL, 2.2)
    assert c.phase is Phase.ALIGN
    cmd = d.command
    # 1.4 m from the band middle: the constant speed C, slowed a little for the 10 cm offset.
    assert cmd.forward_m_s == pytest.approx(0.5 * (1 - 0.1 / 0.5), rel=0.02)
    # Eq. 12, P term with the scheduled gain (2 x the paper's at 30 fps, 120 ms), plus the orbit
    # feed-forward that keeps the entrance in place while yawing.
    k_y = 0.68 * c.schedule.gain_scale_y
    assert c.schedule.gain_scale_y == pytest.approx(2.0)
    assert cmd.right_m_s == pytest.approx(k_y * 0.1 - cmd.yaw_rate_rad_s * c.info.depth_m, rel=0.05)
    assert cmd.down_m_s == pytest.approx(1.06 * c.schedule.gain_scale_z * -0.05, rel=0.05)  # target above: climb
    assert cmd.yaw_rate_rad_s > 0                                 # trapezoid says: yaw right
    assert c.info.depth_m == pytest.approx(3.0, rel=0.02)  # Eq. 7 reads ~1 % long at 10 deg of yaw


def test_align_closer_than_the_band_backs_off_in_proportion():
    c = started(Phase.SEARCH)
    assert c.step(observation(1.2), TEL, 2.2).command.forward_m_s == pytest.approx(-0.5, abs=0.01)  # -C
    c2 = started(Phase.SEARCH)
    c2.step(observation(1.52, right_m=0.05), TEL, 2.2)
    assert c2.step(observation(1.52, right_m=0.05), TEL, 2.23).command.forward_m_s == pytest.approx(-1.5 * 0.08, abs=0.01)
    assert c2.phase is Phase.ALIGN  # 5 cm off: not aligned


def feed(c, obs, t0, t1, dt=1 / 30, tel=TEL):
    """Frames of ``obs`` every ``dt`` from t0 to t1 (exposed 120 ms before); the last decision."""
    t, d, phase = t0, None, c.phase
    while t < t1 - 1e-9 and c.phase is phase and c.pending is None:
        d = c.step(obs(t) if callable(obs) else obs, tel, t, frame_time_s=t - 0.12)
        t += dt
    return d, t


def test_aligned_is_decided_on_the_filtered_errors_over_the_settling_time():
    c = started(Phase.ALIGN)
    # One frame inside the thresholds among frames 3 cm off does not count.
    feed(c, lambda t: observation(1.6, right_m=0.03 if int(t * 30) % 3 else 0.005), 2.2, 3.2)
    assert c.phase is Phase.ALIGN and not c.info.aligned
    # Noisy frames around the centre (+-1.2 cm) are inside on the filtered estimate: enter, within 0.5 s.
    noisy = lambda t: observation(1.6, right_m=0.012 * math.sin(t * 47.0))  # noqa: E731
    d, t = feed(c, noisy, 3.2, 5.0)
    assert c.phase is Phase.ENTER and t < 3.7
    assert c.vision == "entrance"  # visual servo into the box while the entrance is in view
    assert d.command.forward_m_s > 0.2


def fly_tracked(c, tel, t, dt=1 / 30, gust_right_m_s=0.0):
    """Fly the controller's own move (ENTER's into the box, EXIT's out) on an ideal vehicle that does what
    it is told from ``tel`` on (pushed right by ``gust_right_m_s``): the decision it ends with, the time,
    the telemetry then and the largest offset from the move's line."""
    phase, (x, y, z), yaw = c.phase, tel.position_ned_m, tel.yaw_rad
    worst, v = 0.0, (0.0, 0.0, 0.0)
    for _ in range(2000):
        tel = telemetry(t, position_ned_m=(x, y, z), yaw_rad=yaw, velocity_body_m_s=v)
        d = c.step(None, tel, t)
        if not isinstance(d, Velocity) or c.phase is not phase:
            return d, t, tel, worst
        if c._tracker is not None:
            worst = max(worst, track(c._tracker.start, c._tracker.end, (x, y, z), yaw, c._tracker.gains).off_m)
        cmd = d.command
        v = (cmd.forward_m_s, cmd.right_m_s + gust_right_m_s, cmd.down_m_s)
        n, e = rot_z2(yaw, v[0], v[1])
        x, y, z, yaw = x + n * dt, y + e * dt, z + cmd.down_m_s * dt, yaw + cmd.yaw_rate_rad_s * dt
        t += dt
    raise AssertionError("the tracked move never ended")


def test_enter_servo_then_blind_move_to_the_middle_of_the_box():
    c = started(Phase.ALIGN)
    feed(c, observation(1.6, right_m=0.01, down_m=-0.01), 2.2, 3.5)
    assert c.phase is Phase.ENTER

    def at(x, y=0.0):  # odometry as the vehicle closes in (the entrance centre stays at x = 1.6)
        return telemetry(0.0, position_ned_m=(x, y, 0.0))

    # Pushed 6 cm off the line while closing in: stop going forward, correct sideways.
    d = None
    for k in range(10):
        d = c.step(observation(1.3, right_m=0.06), at(0.3, -0.05), 3.5 + k / 30, frame_time_s=3.38 + k / 30)
    assert d.command.forward_m_s == 0.0 and d.command.right_m_s > 0.03
    # Close: the rest is an odometry move through the entrance centre to the middle of the box's depth.
    for k in range(5):
        d = c.step(observation(0.75, right_m=0.0), at(0.85), 4.0 + k / 30, frame_time_s=3.88 + k / 30)
    d = c.step(observation(0.62), at(0.98), 4.3, frame_time_s=4.18)
    assert isinstance(d, Velocity) and c.vision == "none"
    turn_at = c._turn_point_m()
    assert turn_at == pytest.approx(0.5 * (0.01 + 1.19), abs=1e-6)  # walls 1 cm, radius 12 cm: 0.60 m
    # Along the line of entry (the squared-up heading) through the entrance centre to centre + 0.6 m, flown
    # by the controller itself: straight on at the move speed, back onto the line from 2 cm aside.
    centre = c.entry.centre
    assert centre[0] == pytest.approx(1.6, abs=0.02) and abs(centre[1]) < 0.03
    assert d.command.forward_m_s == pytest.approx(c.settings.enter_move_speed_m_s, abs=0.01)
    aside = c.step(None, at(1.0, centre[1] - 0.02), 4.33)
    assert aside.command.right_m_s == pytest.approx(CROSS_GAIN_PER_S * 0.02, abs=2e-3)
    turning, t, tel, worst = fly_tracked(c, at(1.0, centre[1] - 0.02), 4.36, gust_right_m_s=-0.03)
    assert isinstance(turning, Velocity) and c.phase is Phase.TURN
    assert tel.position_ned_m[0] == pytest.approx(centre[0] + turn_at, abs=0.05)
    # pushed 3 cm/s to the left all along, it held within 2.5 cm of the line (P 1.2 /s): no need to get
    # back onto it before the turn
    assert abs(tel.position_ned_m[1] - centre[1]) < 0.026 and worst < 0.026
    assert t - 4.36 < 4.0  # 1.2 m at 0.5 m/s, slowing over its last half metre
    # round at once at the turn rate, flown by the controller too, held where it began
    assert turning.command.yaw_rate_rad_s == pytest.approx(c.settings.turn_rate_rad_s)
    _, t2, turned, _ = fly_tracked(c, tel, t)
    assert c.phase is Phase.ALIGN_EXIT and t2 - t < 3.5  # half round at 90 deg/s, P 2 /s on the last 45 deg
    assert abs(math.remainder(turned.yaw_rad - tel.yaw_rad - math.pi, 2.0 * math.pi)) < math.radians(2.0)
    # held on the entry line's point at its depth (2 cm aside when it began: under recentre_off_m, so round
    # at once, closing on the point meanwhile)
    assert c.entry.along_and_off(c._turner.point)[1:] == pytest.approx((0.0, 0.0), abs=1e-9)
    assert math.dist(turned.position_ned_m, c._turner.point) < 0.01
    assert c._exit_heading == pytest.approx(tel.yaw_rad + math.pi)


def test_the_move_into_the_box_is_along_the_heading_when_squared_up_near_else_along_the_bearing():
    for skew_deg, along_heading in ((4.0, True), (-4.0, True), (12.0, False)):
        c = started(Phase.ALIGN, 0.0)
        feed(c, observation(1.6), 3.0, 4.0)
        assert c.phase is Phase.ENTER
        bearing = c.entry.axis_rad
        # the orbit has turned the heading 3 deg; near, the trapezoid says how squarely it faces the entrance
        # (4 deg: 12 px at 0.7 m, over the paper's 6 px; 12 deg: 36 px)
        turned = telemetry(4.0, yaw_rad=math.radians(3.0))
        feed(c, observation(0.7, yaw_rad=math.radians(skew_deg)), 4.0, 4.5, tel=turned)
        c.step(observation(0.62), turned, 4.5, frame_time_s=4.38)  # close: blind from here
        assert c.vision == "none" and abs(c.filter.value.psi_px) > CFG.thresholds.psi_t_px
        assert c.entry.axis_rad == pytest.approx(math.radians(3.0) if along_heading else bearing)


def test_the_move_into_the_box_waits_short_of_the_opening_while_pushed_far_off_its_line():
    c = started(Phase.ALIGN, 0.0)
    feed(c, observation(1.6), 3.0, 4.0)
    c.step(None, TEL, 4.0)
    # blind 1.6 m short of the entrance, 9 cm aside: the clearance is 11.5 cm (the opening's height less
    # the airframe's, halved), so no way on beyond 8.6 cm off, full speed again within 5.75 cm
    aside = telemetry(4.5, position_ned_m=(0.0, 0.09, 0.0))
    d = c.step(None, aside, 4.5)
    assert c.vision == "none" and d.command.forward_m_s == pytest.approx(0.0, abs=1e-9)
    assert d.command.right_m_s == pytest.approx(-min(CROSS_GAIN_PER_S * 0.09, CROSS_MAX_M_S), abs=2e-3)
    closer = c.step(None, telemetry(4.6, position_ned_m=(0.2, 0.05, 0.0)), 4.6)
    full = math.sqrt(c.settings.enter_move_speed_m_s ** 2 - (CROSS_GAIN_PER_S * 0.05) ** 2)  # the speed limit
    assert closer.command.forward_m_s == pytest.approx(full, abs=0.01)
    turning, _, tel, _ = fly_tracked(c, aside, 4.7)
    assert c.phase is Phase.TURN and abs(tel.position_ned_m[1]) < 0.01


def verdict(obs, confirmed: bool, contradicted: bool = False):
    """``obs`` with the confirmer's verdict, as the mission hands it on (companion.vision.confirm)."""
    return replace(obs, extra={**obs.extra, "confirmed": float(confirmed), "contradicted": float(contradicted)})


def test_align_commits_only_to_a_confirmed_entrance():
    c = started(Phase.ALIGN)
    unconfirmed = verdict(observation(1.6), confirmed=False)
    feed(c, unconfirmed, 2.2, 5.0)  # lined up and in the band for 2.8 s: aligned, but never confirmed
    assert c.phase is Phase.ALIGN and not c.info.aligned
    # one confirmed frame while 6 cm off the line latches; lined up again on unconfirmed frames (the
    # confirmer lets go while the vehicle hovers): the latch holds, enter
    feed(c, verdict(observation(1.6, right_m=0.06), confirmed=True), 5.0, 5.1)
    assert c.phase is Phase.ALIGN
    feed(c, unconfirmed, 5.1, 7.0)
    assert c.phase is Phase.ENTER


def test_a_contradicted_entrance_is_not_entered_until_confirmed_again():
    c = started(Phase.ALIGN)
    feed(c, verdict(observation(1.6), confirmed=True), 2.2, 2.3)
    feed(c, verdict(observation(1.6), confirmed=False, contradicted=True), 2.3, 2.4)
    feed(c, verdict(observation(1.6), confirmed=False), 2.4, 5.0)
    assert c.phase is Phase.ALIGN
    feed(c, verdict(observation(1.6), confirmed=True), 5.0, 6.0)
    assert c.phase is Phase.ENTER


def test_enter_does_not_steer_on_a_contradicted_entrance():
    def entering() -> PassageController:
        c = started(Phase.ALIGN)
        feed(c, verdict(observation(1.6), confirmed=True), 2.2, 3.5)
        assert c.phase is Phase.ENTER
        return c

    aside = lambda t: verdict(observation(1.3, right_m=0.1), confirmed=False, contradicted=True)  # noqa: E731
    c = entering()
    d = c.step(aside(3.6), TEL, 3.6, frame_time_s=3.48)
    # straight on at the servo's last pace, nothing steered toward the contradicted detection
    assert isinstance(d, Velocity) and d.command.right_m_s == 0.0 and d.command.yaw_rate_rad_s == 0.0
    d, _ = feed(c, aside, 3.63, 5.0)
    # then blind, on the estimate ALIGN committed to (dead ahead at 1.6 m), not 10 cm aside
    assert c.vision == "none" and abs(d.command.right_m_s) < 0.01 and d.command.forward_m_s > 0.4
    assert c.entry.centre[1] == pytest.approx(0.0, abs=0.01)
    # the same detection not contradicted is steered on
    c = entering()
    d = c.step(verdict(observation(1.3, right_m=0.1), confirmed=True), TEL, 3.6, frame_time_s=3.48)
    assert isinstance(d, Velocity) and d.command.right_m_s > 0.05


def test_align_that_dithers_past_the_thresholds_enters_after_the_patience_on_wider_ones():
    c = started(Phase.ALIGN)
    # 6 fps, the lateral error dithering +-2.5 cm (gusts): never inside the paper's 1.5 cm
    dither = lambda t: observation(1.6, right_m=0.025 * math.sin(t * 2.1))  # noqa: E731
    feed(c, dither, 2.2, 2.2 + 20.0, dt=1 / 6)
    assert c.phase is Phase.ALIGN
    feed(c, dither, 22.2, 60.0, dt=1 / 6)
    assert c.phase is Phase.ENTER and c.phase_log[-1][1] < 2.2 + 40.0  # before the 60 s ALIGN timeout


def glimpses(c: PassageController, obs, t: float, seen_s: float, until_s: float, dt: float = 1 / 3) -> float:
    """Stints of ALIGN on ``obs`` (a function of t) at 3 fps for ``seen_s``, each ended by 2.7 s without it
    (twice the grace time at 3 fps; missed, centred and not too close: searched for from there) and re-found
    by the search at once."""
    while c.phase in (Phase.SEARCH, Phase.ALIGN) and t < until_s:
        if c.phase is Phase.SEARCH:
            c.step(obs(t), TEL, t, frame_time_s=t - 0.12)  # found again
            assert c.phase is Phase.ALIGN
        feed(c, obs, t + dt, t + seen_s, dt=dt)
        if c.phase is not Phase.ALIGN:
            break
        c.step(None, TEL, t + seen_s)
        c.step(None, TEL, t + seen_s + 2.7)
        assert c.phase is Phase.SEARCH and c.pending is None
        t += seen_s + 2.8
    return t


def test_patience_survives_a_re_acquisition_of_the_same_entrance():
    c = started(Phase.ALIGN)
    # 3 fps, the lateral error dithering +-2.2 cm, the entrance lost after every 6 s of it (random-13-10)
    dither = lambda t: observation(1.6, right_m=0.022 * math.sin(t * 2.1))  # noqa: E731
    t = glimpses(c, dither, 2.2, 6.0, 2.0 + 70.0)
    stints = [b[1] - a[1] for a, b in zip(c.phase_log, c.phase_log[1:]) if a[0] is Phase.ALIGN]
    # no stint was longer than 8.7 s, far under the 20 s patience: the stints added up to it and past it
    assert c.phase is Phase.ENTER and len(stints) >= 4 and max(stints) < 8.8
    assert c.phase_log[-1][1] - 2.1 > c.settings.align_patience_s + 0.4 * c.settings.align_relax_s


def test_patience_starts_afresh_on_an_opening_found_elsewhere():
    c = started(Phase.ALIGN)
    dither = lambda t: observation(1.6, right_m=0.022 * math.sin(t * 2.1))  # noqa: E731
    t = glimpses(c, dither, 2.2, 6.0, 2.2 + 3 * 8.8)
    assert c.phase is Phase.SEARCH and c._patience_s(t) > 15.0
    # the search finds an opening 1 m to the right of where the entrance was lost: not a re-acquisition
    c.step(observation(1.6, right_m=1.0), TEL, t)
    assert c.phase is Phase.ALIGN and c._patience_s(t + 0.5) == pytest.approx(0.5)


def test_yaw_threshold_blocks_entering():
    c = started(Phase.ALIGN)
    feed(c, observation(1.6, yaw_rad=math.radians(25)), 3.0, 4.0)
    assert c.phase is Phase.ALIGN
    assert abs(c.info.yaw_error_px) > CFG.thresholds.psi_t_px


def walk_to_align_exit() -> PassageController:
    c = started(Phase.ALIGN, 0.0)
    feed(c, observation(1.6), 3.0, 4.0)
    assert c.phase is Phase.ENTER
    c.step(None, TEL, 4.0)  # the entrance out of view at once: blind from here
    turning, t, tel, _ = fly_tracked(c, TEL, 4.5)
    assert isinstance(turning, Velocity) and c.phase is Phase.TURN
    _, t, _, _ = fly_tracked(c, tel, t)
    assert c.phase is Phase.ALIGN_EXIT and t < 14.0  # what follows flies on from 14.1 s
    return c


def test_full_mission_sequence_succeeds():
    c = walk_to_align_exit()
    assert c.vision == "exit"
    facing = telemetry(14.1, yaw_rad=math.pi)  # turned round
    d = c.step(observation(1.2, source="homography"), facing, 14.1)
    assert d.command.forward_m_s > 0 and d.command.yaw_rate_rad_s == 0.0  # no yaw control inside
    d, t = feed(c, observation(0.83, source="homography"), 14.2, 15.5, tel=facing)
    assert c.phase is Phase.EXIT and d.command.forward_m_s == pytest.approx(c.settings.exit_speed_m_s)
    land, t, tel, _ = fly_tracked(c, facing, t)
    assert isinstance(land, Land) and c.phase is Phase.LAND and c.outcome.success and c.outcome.exit_by == "exit"
    # out along the exit axis (south) to 0.83 m + the clearance + the airframe's radius
    assert -tel.position_ned_m[0] == pytest.approx(0.83 + 0.5 + CFG.airframe.radius_m, abs=0.05)
    c.action_done(22.0)
    assert c.finished
    phases = [p for p, _ in c.phase_log]
    assert phases == [Phase.TAKEOFF, Phase.SEARCH, Phase.ALIGN, Phase.ENTER, Phase.TURN, Phase.ALIGN_EXIT,
                      Phase.EXIT, Phase.LAND]


def test_end_action_hold():
    from dataclasses import replace

    c = PassageController(replace(CFG, end_action="hold"))
    c.step(None, TEL, 0.0)
    c.action_done(1.0)
    c.phase = Phase.EXIT
    c._exit = (0.8, 0.0, 0.0)
    assert isinstance(c.step(None, TEL, 5.0), Velocity)
    hold, _, _, _ = fly_tracked(c, TEL, 5.0)
    assert isinstance(hold, Hold) and c.phase is Phase.HOLD and c.outcome.success


def test_turn_is_half_a_turn_whatever_pnp_says():
    from dataclasses import replace

    from companion.vision.observation import WindowPose

    c = started(Phase.ALIGN)
    pose = WindowPose(center_cam_m=(0, 0, 1.6), normal_yaw_rad=math.radians(7), rvec=(0, 0, 0), reprojection_px=0.1)
    obs = replace(observation(1.6), pose=pose)  # IPPE's ambiguous yaw near square-on views is not trusted
    feed(c, obs, 3.0, 4.0)
    assert isinstance(c.step(None, TEL, 4.0), Velocity)  # one frame without the entrance: keep the line
    turning, t, tel, _ = fly_tracked(c, TEL, 4.5)
    assert c._turner.yaw_rad == pytest.approx(math.pi)
    assert turning.command.yaw_rate_rad_s == pytest.approx(math.radians(90))
    _, _, turned, _ = fly_tracked(c, tel, t)
    assert abs(math.remainder(turned.yaw_rad - tel.yaw_rad - math.pi, 2.0 * math.pi)) < math.radians(2.0)


def test_entrance_lost_near_grace_then_hover_then_back_off_and_search():
    c = started(Phase.SEARCH)
    # near (under ControllerSettings.close_in_beyond_m) and off-centre (168 px): it left the view by the side
    c.step(observation(1.8, right_m=0.65), TEL, 3.0)
    d = c.step(None, TEL, 3.1)  # inside the grace period: keep the lateral command, no forward
    assert d.command.forward_m_s == 0.0 and d.command.right_m_s > 0.1
    assert c.step(None, TEL, 3.7).command == HOVER  # after lost_hold_after_s
    back = c.step(None, TEL, 3.1 + 1.51)  # ControllerSettings.lost_back_off_after_s
    assert isinstance(back, Move) and back.forward_m == pytest.approx(-0.4)
    c.action_done(10.0)
    assert c.phase is Phase.SEARCH


def test_entrance_lost_far_closes_in_toward_it_within_its_budgets_then_searches_there():
    c = started(Phase.SEARCH)
    s = c.settings
    assert (s.close_in_beyond_m, s.close_in_step_m, s.close_in_stop_m) == pytest.approx((2.0, 0.5, 2.1))
    start = telemetry(2.05, height_m=1.0)
    c.heights = None
    c.step(None, start, 2.05)  # the height window: 0.7 .. 1.8 m
    # Glimpses 3.2 m ahead, 0.4 m to the right, 0.3 m below, then nothing: lost far away.
    for k in range(3):
        c.step(observation(3.2, right_m=0.4, down_m=0.3), telemetry(2.2 + k / 30, height_m=1.0), 2.2 + k / 30)
    assert c.phase is Phase.ALIGN and c.entry.sightings == 3
    c.step(None, telemetry(2.4, height_m=1.0), 2.4)
    move = c.step(None, telemetry(4.0, height_m=1.0), 4.0)
    # toward it, not away: 0.5 m along the line to it (3.2, 0.4, 0.3) from the origin
    assert isinstance(move, Move) and move.speed_m_s == pytest.approx(s.close_in_speed_m_s)
    k = 0.5 / math.hypot(3.2, 0.4)
    assert (move.forward_m, move.right_m, move.down_m) == pytest.approx((3.2 * k, 0.4 * k, 0.3 * k), abs=0.02)
    c.action_done(6.0)
    assert c.phase is Phase.SEARCH
    # the search looks toward it: a bearing of atan(0.4 / 2.7) from the new place
    here = telemetry(6.1, position_ned_m=(move.forward_m, move.right_m, move.down_m), height_m=0.95)
    c.step(None, here, 6.1)
    c.step(None, here, 6.7)
    assert c.search.plan[0].yaw_rad == pytest.approx(math.atan2(0.4 - move.right_m, 3.2 - move.forward_m), abs=0.02)
    # Seen again 2.5 m away and lost: closing in stops 2.1 m from it (0.4 m of the 0.5 m step).
    at = (3.2 - 2.5, 0.4, 0.3)
    for k in range(3):
        c.step(observation(2.5), telemetry(7.0 + k / 30, position_ned_m=at, height_m=0.7), 7.0 + k / 30)
    c.step(None, telemetry(7.2, position_ned_m=at, height_m=0.7), 7.2)
    move = c.step(None, telemetry(8.8, position_ned_m=at, height_m=0.7), 8.8)
    assert isinstance(move, Move) and move.forward_m == pytest.approx(0.4, abs=0.02) and abs(move.right_m) < 0.02
    c.action_done(10.0)
    # Lost far again at the stop distance: no move at all (neither closer nor back): search from there.
    at = (3.2 - 2.1, 0.4, 0.3)
    for k in range(3):
        c.step(observation(2.1), telemetry(11.0 + k / 30, position_ned_m=at, height_m=0.7), 11.0 + k / 30)
    c.step(None, telemetry(11.2, position_ned_m=at, height_m=0.7), 11.2)
    d = c.step(None, telemetry(12.8, position_ned_m=at, height_m=0.7), 12.8)
    assert isinstance(d, Velocity) and d.command == HOVER and c.phase is Phase.SEARCH
    assert c.closed_in_m == pytest.approx(0.9, abs=0.03)


def test_closing_in_never_descends_under_the_height_window_nor_exceeds_its_budget():
    c = started(Phase.SEARCH)
    c.heights = None
    c.step(None, telemetry(2.05, height_m=0.8), 2.05)  # window 0.5 .. 1.6 m
    t, x = 2.2, 0.0
    moves = []
    for _ in range(5):
        tel = telemetry(t, position_ned_m=(x, 0.0, 0.0), height_m=0.6)
        for k in range(3):  # a lure that keeps 4 m ahead, 1 m below: the budget ends the chase
            c.step(observation(4.0, down_m=1.0), replace(tel, time_s=t + k / 30), t + k / 30)
        c.step(None, tel, t + 0.2)
        d = c.step(None, tel, t + 1.8)
        if not isinstance(d, Move):
            break
        assert d.down_m <= 0.6 - 0.5 + 1e-9  # never below the window's low edge (0.5 m)
        moves.append(d)
        c.action_done(t + 3.0)
        x += d.forward_m
        t += 4.0
    assert sum(m.forward_m for m in moves) == pytest.approx(c.settings.close_in_budget_m, abs=0.02)
    assert c.phase is Phase.SEARCH


def test_entrance_missed_centred_and_not_too_close_is_searched_for_from_where_it_was():
    c = started(Phase.SEARCH)
    assert c.settings.lost_edge_fraction == pytest.approx(0.3)
    # glimpses 1.8 m away, 5 cm aside (13 px): the detector missed it, the vehicle did not lose it
    c.step(observation(1.8, right_m=0.05), TEL, 3.0)
    c.step(None, TEL, 3.1)
    d = c.step(None, TEL, 3.1 + 1.51)
    assert isinstance(d, Velocity) and d.command == HOVER and c.phase is Phase.SEARCH  # no back-off
    assert c.reacquired == 1
    # closer than D_t1 (1.55 m), centred: it left the view by being too close: back off
    c.step(observation(1.45, right_m=0.05), TEL, 5.0)
    c.step(None, TEL, 5.1)
    d = c.step(None, TEL, 5.1 + 1.51)
    assert isinstance(d, Move) and d.forward_m == pytest.approx(-0.4)


def test_back_off_and_search_never_trade_height_for_the_entrance():
    c = started(Phase.SEARCH)
    low = telemetry(2.1, height_m=0.2)  # under the 0.3 m floor margin
    c.heights = None
    c.step(None, telemetry(2.05, height_m=1.0), 2.05)  # the start height is taken on the first search tick
    assert c.heights.low_m == pytest.approx(0.7) and c.heights.floor_margin_m == pytest.approx(0.3)
    assert c.search_heights.low_m == pytest.approx(0.4)  # the search plan's own steps go 0.6 m down, moves 0.3
    c.step(observation(1.8, right_m=0.65, down_m=0.3), telemetry(2.2, height_m=1.0), 2.2)  # seen low, aside, lost
    assert c.phase is Phase.ALIGN
    coast = c.step(None, low, 2.3)
    assert coast.command.down_m_s < 0  # climbing back over the floor margin, whatever the last command was
    back = c.step(None, low, 2.3 + 1.6)
    assert isinstance(back, Move) and back.down_m == pytest.approx(-0.5)  # back to the window's low edge
    c.action_done(5.0)
    for k in range(40):  # the search itself never descends under the window
        d = c.step(None, telemetry(5.0 + k * 0.1, height_m=0.69), 5.0 + k * 0.1)
        assert d.command.down_m_s <= 0.0


def test_aligning_on_a_low_entrance_descends_to_it_but_never_under_the_floor_margin():
    c = started(Phase.SEARCH)
    c.heights = None
    c.step(None, telemetry(2.05, height_m=1.0), 2.05)  # window 0.7 .. 1.8 m, floor margin 0.3 m
    d = c.step(observation(2.5, down_m=0.5), telemetry(2.2, height_m=1.0), 2.2)
    assert c.phase is Phase.ALIGN
    assert d.command.down_m_s > 0.05  # an entrance 0.5 m below: ALIGN descends under the search window
    for k in range(5):  # a lure low on a wall pulls it down to 0.25 m: climbing back, whatever the error
        d = c.step(observation(2.5, down_m=0.6), telemetry(2.3 + k / 30, height_m=0.25), 2.3 + k / 30)
        assert d.command.down_m_s <= -0.15 + 1e-9
    d = c.step(observation(2.5, down_m=0.5), telemetry(2.5, height_m=None), 2.5)
    assert d.command.down_m_s > 0.05  # no range reading: the servo alone (a vehicle without a range sensor)


def test_backing_off_stops_at_the_start_line_and_searches_from_there():
    c = started(Phase.SEARCH)  # the search began at the origin, heading north (TEL)
    c.step(observation(1.8, right_m=0.65), TEL, 2.1)  # seen near and aside, then lost
    assert c.start_line is not None and c.settings.back_off_behind_start_m == pytest.approx(0.5)
    c.step(None, telemetry(3.0, position_ned_m=(-0.3, 0.0, -1.0)), 3.0)
    back = c.step(None, telemetry(4.6, position_ned_m=(-0.3, 0.0, -1.0)), 4.6)
    assert isinstance(back, Move) and back.forward_m == pytest.approx(-0.2)  # only to 0.5 m behind the start
    c.action_done(6.0)
    c.step(observation(1.8, right_m=0.65), TEL, 6.1)
    assert c.phase is Phase.ALIGN
    c.step(None, telemetry(6.2, position_ned_m=(-0.5, 0.0, -1.0)), 6.2)
    d = c.step(None, telemetry(7.8, position_ned_m=(-0.5, 0.0, -1.0)), 7.8)  # on the limit: no move back
    assert isinstance(d, Velocity) and d.command == HOVER and c.phase is Phase.SEARCH


def test_lost_too_often_lands():
    c = started(Phase.SEARCH)
    c.step(observation(1.8, right_m=0.65), TEL, 2.1)
    t = 3.0
    n = c.settings.max_reacquire
    assert n == 8
    for _ in range(n):
        c.step(None, TEL, t)
        back = c.step(None, TEL, t + 1.6)
        assert isinstance(back, Move)
        c.action_done(t + 3.0)
        c.step(observation(1.8, right_m=0.65), TEL, t + 3.1)
        assert c.phase is Phase.ALIGN
        t += 4.0
    c.step(None, TEL, t)
    assert isinstance(c.step(None, TEL, t + 1.6), Land)
    assert not c.outcome.success and f"lost during alignment {n + 1} times" in c.outcome.reason


def inside_telemetry(t: float, c: PassageController, along_m: float, off_m: float = 0.0, yaw: float = math.pi):
    """Odometry as it reads inside the box: ``along_m`` past the entrance centre, ``off_m`` to the side."""
    x, y, z = c.entry.point(along_m)
    return telemetry(t, position_ned_m=(x, y + off_m, z), yaw_rad=yaw)


def test_exit_not_seen_holds_searches_in_place_then_retraces_the_entry_path():
    c = walk_to_align_exit()
    tel = inside_telemetry(14.1, c, 0.6, off_m=0.05)   # 5 cm to the left of the line, facing the exit
    assert c.step(None, tel, 14.1).command == HOVER                      # stop first
    hold = c.step(None, tel, 14.8).command                               # then hold on the entry line
    assert hold.right_m_s == pytest.approx(0.05, abs=1e-3)
    # ... backing (facing the exit) from 0.6 m to where the exit is all in view, the middle of Part 2's band
    # (0.825 m), at the hold's 0.15 m/s at most
    assert hold.forward_m_s == pytest.approx(-0.15, abs=1e-6)
    there = c.step(None, inside_telemetry(14.9, c, 0.825, off_m=0.05), 14.9).command
    assert abs(there.forward_m_s) < 1e-3 and there.right_m_s == pytest.approx(0.05, abs=1e-3)
    assert hold.yaw_rate_rad_s == 0.0
    swing = [c.step(None, tel, 14.1 + s).command for s in (1.7, 2.2, 2.7, 3.5, 4.0, 4.5)]
    rates = [cmd.yaw_rate_rad_s for cmd in swing]
    assert max(rates) > 0.05 and min(rates) < -0.05                      # search in place: a yaw swing
    assert all(cmd.right_m_s == pytest.approx(0.05, abs=1e-3) for cmd in swing)  # still holding the line
    assert c.phase is Phase.ALIGN_EXIT
    t = 14.1 + CFG.timeouts.lost_abort_after_s + 0.01
    back = c.step(None, tel, t)
    assert c.phase is Phase.RETRACE and isinstance(back, Velocity)
    # First back onto the entry line (5 cm to the left while facing the exit: right in the level frame),
    # slowly on toward the opening meanwhile (the clearance is 11.5 cm: the way slows from full at a quarter
    # of it off the line to none at half, 5.75 cm) ...
    assert back.command.right_m_s == pytest.approx(CROSS_GAIN_PER_S * 0.05, abs=1e-3)
    assert back.command.forward_m_s == pytest.approx(0.5 * (0.0575 - 0.05) / 0.02875, abs=1e-3)
    # ... then out along it to the clearance beyond the entrance plane, flown by the controller
    out = CFG.airframe.radius_m + 0.5
    end, t, tel, worst = fly_tracked(c, tel, t)
    assert isinstance(end, Land) and c.phase is Phase.LAND and c.outcome.success and c.outcome.exit_by == "retrace"
    assert "exit not seen" in c.outcome.reason and "retracing" in c.outcome.reason
    along, lateral, vertical = c.entry.along_and_off(tel.position_ned_m)
    assert along == pytest.approx(-out, abs=0.05) and abs(lateral) < 0.01 and abs(vertical) < 0.01
    assert worst <= 0.05 + 1e-6


def test_wandered_off_the_line_after_the_blind_move_gets_back_on_it_before_turning():
    c = started(Phase.ALIGN, 0.0)
    feed(c, observation(1.6), 3.0, 4.0)
    c.step(None, TEL, 4.0)
    # the move ends at the turning point 6 cm to the east of the entry line (the vehicle faces north, into
    # the box) and 2 cm high: swung aside by the box's turbulence
    point = c.entry.point(0.6)
    x, y, z = point[0], point[1] + 0.06, point[2] - 0.02
    back = c.step(None, telemetry(10.0, position_ned_m=(x, y, z)), 10.0)
    assert isinstance(back, Velocity) and c.phase is Phase.TURN
    g = c.settings.turn_hold_gain_per_s  # back west and down, not turning yet
    assert (back.command.right_m_s, back.command.down_m_s) == pytest.approx((-0.06 * g, 0.02 * g), abs=1e-6)
    assert back.command.yaw_rate_rad_s == 0.0
    # an ideal vehicle: the turn begins once within 2 cm of the point sideways (two thirds of recentre_off_m)
    t, yaw, first_turn_off = 10.0, 0.0, None
    while c.phase is Phase.TURN:
        d = c.step(None, telemetry(t, position_ned_m=(x, y, z), yaw_rad=yaw), t)
        cmd = d.command
        if cmd.yaw_rate_rad_s != 0.0 and first_turn_off is None:
            first_turn_off = math.hypot(x - point[0], y - point[1])
        n, e = rot_z2(yaw, cmd.forward_m_s, cmd.right_m_s)
        x, y, z, yaw = x + n / 30, y + e / 30, z + cmd.down_m_s / 30, yaw + cmd.yaw_rate_rad_s / 30
        t += 1 / 30
    assert 0.015 < first_turn_off <= 0.0201
    assert c.phase is Phase.ALIGN_EXIT and t - 10.0 < 4.5
    assert abs(math.remainder(yaw - math.pi, 2.0 * math.pi)) < math.radians(2.0)
    assert math.dist((x, y, z), point) < 0.01


def test_retrace_squares_up_to_the_entry_line_before_leaving():
    c = walk_to_align_exit()
    yawed = c.entry.axis_rad + math.pi + math.radians(15.0)      # the in-place search left it 15 deg off
    tel = inside_telemetry(14.1, c, 0.6, yaw=yawed)
    c.step(None, tel, 14.1)
    t = 14.1 + CFG.timeouts.lost_abort_after_s + 0.01
    turn = c.step(None, tel, t)
    assert c.phase is Phase.RETRACE and isinstance(turn, Velocity)
    assert c._turner.yaw_rad == pytest.approx(math.radians(-15.0), abs=1e-9)
    assert turn.command.yaw_rate_rad_s < 0.0 and turn.command.forward_m_s == pytest.approx(0.0, abs=1e-9)
    # the turn, then the way out along the line, one after the other in the same phase
    end, t, tel, _ = fly_tracked(c, tel, t)
    assert isinstance(end, Land) and c.phase is Phase.LAND and c.outcome.success and c.outcome.exit_by == "retrace"
    assert abs(math.remainder(tel.yaw_rad - c.entry.axis_rad - math.pi, 2 * math.pi)) < math.radians(2.0)
    along, lateral, _ = c.entry.along_and_off(tel.position_ned_m)
    assert along == pytest.approx(-(CFG.airframe.radius_m + 0.5), abs=0.05) and abs(lateral) < 0.01


def test_a_retrace_that_cannot_get_out_times_out_into_a_landing():
    c = walk_to_align_exit()
    tel = inside_telemetry(14.1, c, 0.6)
    c.step(None, tel, 14.1)
    t = 14.1 + CFG.timeouts.lost_abort_after_s + 0.01
    assert isinstance(c.step(None, tel, t), Velocity) and c.phase is Phase.RETRACE
    # pinned where it is (against the box, say): the phase's own time-out lands it, inside
    d = c.step(None, tel, t + CFG.timeouts.retrace_s + 0.1)
    assert isinstance(d, Land) and not c.outcome.success and "RETRACE took longer" in c.outcome.reason


def _across_exit_axis(c, cmd, yaw):
    """A body-frame command's (along, across) the exit axis, from the controller's exit heading."""
    d = yaw - c._exit_heading
    return (cmd.forward_m_s * math.cos(d) - cmd.right_m_s * math.sin(d),
            cmd.forward_m_s * math.sin(d) + cmd.right_m_s * math.cos(d))


def test_align_exit_centres_on_the_exit_axis_not_in_the_view_of_a_yawed_vehicle():
    # random-3-43: the in-place search left the vehicle yawed 15 deg; it saw the exit straight ahead and,
    # servoing on the errors across its heading, slid 20 cm off the axis into the side wall
    c = walk_to_align_exit()
    yawed = c._exit_heading + math.radians(15.0)
    tel = inside_telemetry(14.1, c, 0.6, yaw=yawed)
    d = c.step(observation(0.8), tel, 14.1)                    # centred in the view, 0.8 m ahead
    assert c.info.y_error_m == pytest.approx(0.8 * math.sin(math.radians(15.0)), abs=0.01)
    along, across = _across_exit_axis(c, d.command, yawed)
    assert across > 0.05                                      # toward the axis (the vehicle is left of it)
    assert d.command.yaw_rate_rad_s == pytest.approx(-math.radians(30.0), abs=1e-6)  # back to the heading
    # on the axis but still yawed 15 deg: never aligned, however long (the heading is not the exit's)
    on_axis = observation(0.8 * math.cos(math.radians(15.0)), right_m=-0.8 * math.sin(math.radians(15.0)))
    feed(c, on_axis, 14.2, 20.0, tel=tel)
    assert c.phase is Phase.ALIGN_EXIT and abs(c.info.y_error_m) < 0.005


def test_align_exit_acts_on_the_error_of_now_not_on_the_frame_of_a_latency_ago():
    # a stress world of 400 ms video latency at 10 fps: servoing on the errors from the pose each frame was
    # exposed at, the lateral loop swung +-10 cm with a 4 s period until ALIGN_EXIT timed out (3 of 4 flights,
    # 5 collisions); what the vehicle flew since the exposure is in the odometry
    c = walk_to_align_exit()
    heading = c._exit_heading
    then = inside_telemetry(14.1, c, 0.6, yaw=heading)
    c.step(None, then, 14.1)                                   # the pose at the exposure, in the history
    now = inside_telemetry(14.5, c, 0.5, off_m=0.06, yaw=heading)  # since then: 10 cm on, 6 cm aside
    d = c.step(observation(0.8, source="homography"), now, 14.5, frame_time_s=14.1)  # centred, 0.8 m ahead
    dx = now.position_ned_m[0] - then.position_ned_m[0]
    dy = now.position_ned_m[1] - then.position_ned_m[1]
    right = -math.sin(heading) * dx + math.cos(heading) * dy  # how far the vehicle moved to its right
    assert abs(right) == pytest.approx(0.06, abs=1e-6)
    assert c.info.y_error_m == pytest.approx(-right, abs=2e-3)  # the exit is now that far the other way
    assert c.info.depth_m == pytest.approx(0.7, abs=5e-3)      # and 10 cm nearer
    assert d.command.right_m_s * -right > 0 and abs(d.command.right_m_s) > 0.03  # toward it
    # the same frame decided on at once (no motion since): centred, no lateral command
    c2 = walk_to_align_exit()
    d2 = c2.step(observation(0.8, source="homography"), then, 14.1, frame_time_s=14.1)
    assert abs(c2.info.y_error_m) < 1e-6 and abs(d2.command.right_m_s) < 1e-6


def test_held_short_of_the_exit_moves_end_it_is_out_once_past_the_plane_and_pinned_before_it():
    out = 0.5 + CFG.airframe.radius_m  # the exit move's end beyond the entrance plane
    # the plane 0.3 m ahead (pinned in the box) and 0.11 - out ahead (past it: 11 cm from the end, held
    # there by a head wind)
    for plane_m, success in ((0.3, False), (0.11 - out, True)):
        c = PassageController(CFG)
        c.step(None, TEL, 0.0)
        c.action_done(1.0)
        c.phase, c._exit = Phase.EXIT, (plane_m, 0.0, 0.0)
        t = 5.0
        while c.phase is Phase.EXIT:  # the odometry never moves
            d = c.step(None, TEL, t)
            t += 0.1
            assert t < 10.0
        assert t - 5.0 == pytest.approx(3.0, abs=0.2) and isinstance(d, Land) and c.outcome.success is success
        assert ("got nowhere" in c.outcome.reason) is not success


def test_exit_move_runs_along_the_exit_axis():
    c = walk_to_align_exit()
    dyaw = math.radians(4.0)                                  # within the 5 deg heading tolerance
    tel = inside_telemetry(14.1, c, 0.6, yaw=c._exit_heading + dyaw)
    on_axis = observation(0.8 * math.cos(dyaw), right_m=-0.8 * math.sin(dyaw), source="homography")
    d, t = feed(c, on_axis, 14.1, 16.0, tel=tel)
    assert c.phase is Phase.EXIT
    assert math.atan2(d.command.right_m_s, d.command.forward_m_s) == pytest.approx(-dyaw, abs=1e-6)  # 4 deg undone
    land, _, end, worst = fly_tracked(c, tel, t)
    assert isinstance(land, Land) and c.outcome.success
    # out along the exit axis (south, the entry line turned round) through the exit 0.8 m ahead, to the
    # clearance beyond it, held on that line
    out = 0.8 + 0.5 + CFG.airframe.radius_m
    assert end.position_ned_m[0] == pytest.approx(tel.position_ned_m[0] - out, abs=0.05)
    assert abs(end.position_ned_m[1] - tel.position_ned_m[1]) < 0.005 and worst < 0.005


def test_range_sensor_inside_the_box_corrects_the_odometry_height_for_the_retrace():
    from dataclasses import replace
    c = walk_to_align_exit()
    floor_to_centre = 0.5 * CFG.box.height_m - CFG.box.wall_thickness_m   # 36.5 cm
    # the odometry says: on the entry line, at the entrance's height; the range sensor: 12 cm too high
    tel = replace(inside_telemetry(14.1, c, 0.6), height_m=floor_to_centre + 0.12)
    c.step(None, tel, 14.1)
    assert c.corrected(tel).position_ned_m[2] == pytest.approx(tel.position_ned_m[2] - 0.12, abs=1e-9)
    # 12 cm of vertical error is more than the opening's 11.5 cm of clearance: the retrace goes down first,
    # not on toward the opening
    t = 14.1 + CFG.timeouts.lost_abort_after_s + 0.01
    down = c.step(None, replace(tel, time_s=t), t).command
    assert c.phase is Phase.RETRACE
    assert down.down_m_s == pytest.approx(min(CROSS_GAIN_PER_S * 0.12, CROSS_MAX_M_S), abs=1e-3)
    assert abs(down.right_m_s) < 1e-3
    assert down.forward_m_s == pytest.approx(0.0, abs=1e-9)
    # once down on the line, the way out is level
    x, y, z = tel.position_ned_m
    on_line = replace(tel, time_s=t + 1.0, position_ned_m=(x, y, z + 0.12), height_m=floor_to_centre)
    level = c.step(None, on_line, t + 1.0).command
    assert level.down_m_s == pytest.approx(0.0, abs=1e-3) and level.forward_m_s > 0.4


def test_the_hold_inside_is_at_the_height_the_box_floor_gives_not_the_odometrys():
    from dataclasses import replace
    c = walk_to_align_exit()
    floor_to_centre = 0.5 * CFG.box.height_m - CFG.box.wall_thickness_m
    # the odometry says: on the entry line; the range sensor: 9 cm low (sunk with its odometry: rig-26-28)
    tel = replace(inside_telemetry(14.1, c, 0.6), height_m=floor_to_centre - 0.09)
    c.step(None, tel, 14.1)
    hold = c.step(None, replace(tel, time_s=14.8), 14.8).command  # the exit not seen: hold on the line
    assert c.phase is Phase.ALIGN_EXIT
    assert hold.down_m_s == pytest.approx(-c.settings.inside_hold_gain_per_s * 0.09, abs=1e-3)  # up 9 cm


def test_backing_away_from_a_near_exit_stops_short_of_the_back_wall():
    from companion.control.inside import deepest_hold_m

    deepest = deepest_hold_m(CFG.box, CFG.airframe)  # the back wall's margin, past the entrance plane
    for along_m in (deepest - 0.05, deepest + 0.05):
        c = walk_to_align_exit()
        # the exit seen 0.45 m ahead, nearer than Part 2's band (0.70-0.95 m): back off, at the approach's speed
        d, t = feed(c, observation(0.45, source="homography"), 14.1, 14.6, tel=inside_telemetry(14.1, c, 0.45))
        assert c.phase is Phase.ALIGN_EXIT and d.command.forward_m_s < -0.3
        # lost while backing (rig-26-42): the coast backs on only as far as the odometry leaves room for
        coast = c.step(None, inside_telemetry(t, c, along_m), t).command
        room = max(0.0, deepest - along_m)
        assert coast.forward_m_s == pytest.approx(-c.settings.inside_hold_gain_per_s * room, abs=1e-6)


def test_range_readings_that_cannot_be_the_box_floor_are_ignored():
    from dataclasses import replace
    c = walk_to_align_exit()
    tel = replace(inside_telemetry(14.1, c, 0.6), height_m=1.4)  # the ground through an open floor: 1 m off
    c.step(None, tel, 14.1)
    assert c.corrected(tel) is tel


def test_retrace_refused_when_the_odometry_may_have_drifted_more_than_the_clearance():
    c = walk_to_align_exit()
    c.step(None, inside_telemetry(14.1, c, 0.6), 14.1)
    # 60 s inside without a sight of the entrance: 24 cm of possible drift against 15 cm of clearance.
    late = 14.1 + 40.0
    c.phase_started_s = late - 1.0  # (not timed out)
    c._lost_since = late - 6.0
    d = c.step(None, inside_telemetry(late, c, 0.6), late)
    assert isinstance(d, Land) and not c.outcome.success
    assert "unsafe" in c.outcome.reason and "landing inside" in c.outcome.reason


def test_align_exit_timeout_inside_retraces_instead_of_landing():
    c = walk_to_align_exit()
    t0 = c.phase_started_s
    tel = inside_telemetry(14.1, c, 0.6)
    # The exit in view all along but never aligned (5 cm off): the phase times out.
    d, t = feed(c, observation(0.8, right_m=0.05, source="homography"), 14.1, t0 + CFG.timeouts.align_exit_s + 0.5,
                dt=0.1, tel=tel)
    assert c.phase is Phase.RETRACE and isinstance(d, Velocity) and c._tracker is not None
    assert t == pytest.approx(t0 + CFG.timeouts.align_exit_s, abs=0.2)  # the next 0.1 s tick


def test_exit_detections_that_disagree_with_the_track_count_as_not_seen():
    c = walk_to_align_exit()
    c.settings = replace(c.settings, entrance_fix_sightings=5)  # the 9 sightings of the walk place it
    assert c.entry.sightings >= c.settings.entrance_fix_sightings
    tel = inside_telemetry(14.1, c, 0.6)
    # seen from inside 0.5 m to the side of where the entrance is known to be (0.6 m ahead): not the exit
    wrong = observation(0.8, right_m=0.5, source="homography")
    d, t = feed(c, wrong, 14.1, 14.0 + 10.0, dt=0.1, tel=tel)
    assert c.outliers > 0
    # the lost timer ran: out by the entry path after timeouts.lost_abort_after_s, not after the phase timeout
    assert c.phase is Phase.RETRACE and isinstance(d, Velocity) and d.command.forward_m_s > 0.4
    assert t == pytest.approx(14.1 + CFG.timeouts.lost_abort_after_s, abs=0.15)


def test_align_exit_held_off_the_thresholds_exits_after_the_patience_on_wider_ones():
    c = walk_to_align_exit()
    t0 = c.phase_started_s
    tel = inside_telemetry(14.1, c, 0.6)
    # 6 fps, the exit held 2.2 cm to the side (gusts against the lateral loop): outside the paper's 1.5 cm
    off = observation(0.83, right_m=0.022, source="homography")
    feed(c, off, 14.1, t0 + 20.0, dt=1 / 6, tel=tel)
    assert c.phase is Phase.ALIGN_EXIT
    d, t = feed(c, off, t0 + 20.0, t0 + CFG.timeouts.align_exit_s + 1.0, dt=1 / 6, tel=tel)
    # out by the exit once the limit has grown past 2.2 cm (x 1.47: after 24.7 s, ALIGN_EXIT's cap of 3 x
    # reached at 40 s), well before the retrace
    s = c.settings
    grown = s.align_patience_s + (0.022 / 0.015 - 1.0) / (s.exit_relax_max - 1.0) * s.align_relax_s
    assert grown == pytest.approx(24.67, abs=0.01)
    assert c.phase is Phase.EXIT and isinstance(d, Velocity) and t0 + grown < t < t0 + grown + 4.0


def test_align_timeout_and_mission_timeout():
    c = started(Phase.ALIGN)
    d = c.step(observation(3.0), TEL, 2.1 + CFG.timeouts.align_s + 0.1)
    assert isinstance(d, Land) and "ALIGN took longer" in c.outcome.reason
    c2 = started(Phase.SEARCH)
    c2.config = replace(CFG, timeouts=replace(CFG.timeouts, outside_s=CFG.timeouts.mission_s + 10.0))
    c2.step(observation(3.0), TEL, 10.0)
    d2 = c2.step(observation(3.0), TEL, CFG.timeouts.mission_s + 1.0)
    assert isinstance(d2, Land) and "mission" in c2.outcome.reason


def test_outside_budget_ends_a_flight_that_keeps_losing_the_entrance():
    c = started(Phase.SEARCH)  # outside since t = 2.0
    assert CFG.timeouts.outside_s == pytest.approx(75.0)
    t = 2.1
    while c.phase in (Phase.SEARCH, Phase.ALIGN):
        # each cycle: 20 s of searching, a sighting 1.8 m away, lost, a back-off: every phase under its timeout
        assert c.step(None, TEL, t).__class__ is Velocity
        t += 20.0
        d = c.step(observation(1.8, right_m=0.65), TEL, t)
        if c.phase is Phase.ALIGN:
            c.step(None, TEL, t + 0.1)
            d = c.step(None, TEL, t + 1.7)
            assert isinstance(d, Move) and d.forward_m < 0
            c.action_done(t + 2.5)
            t += 2.6
    assert isinstance(d, Land) and c.phase is Phase.LAND and not c.outcome.success
    assert "outside_s = 75 s" in c.outcome.reason and c.reacquired < c.settings.max_reacquire
    assert 2.0 + 75.0 < t < 2.0 + 75.0 + 23.0


def test_failed_action_lands():
    c = started(Phase.SEARCH)
    c.step(observation(1.8, right_m=0.65), TEL, 3.0)  # near, then lost by the side: a back-off
    c.step(None, TEL, 3.1)
    back = c.step(None, TEL, 3.1 + 1.51)
    assert isinstance(back, Move)
    c.action_failed(5.0, RuntimeError("odometry lost"))
    assert c.phase is Phase.LAND and not c.outcome.success
    assert "Move failed: odometry lost" in c.outcome.reason
    assert isinstance(c.step(None, TEL, 5.1), Land)
    c.action_failed(6.0, RuntimeError("motor"))
    assert c.finished and not c.outcome.success


def test_a_distractor_seen_again_and_again_elsewhere_never_replaces_the_entrance():
    c = started(Phase.SEARCH)
    c.step(observation(3.0, right_m=0.02), TEL, 2.2)
    d, t = feed(c, lambda t: observation(3.0, right_m=0.02), 2.23, 3.0)   # the entrance, ahead
    assert c.phase is Phase.ALIGN and c.entry.sightings >= 15
    # A poster 1.4 m to the left at 3.5 m, detected on every frame from now on: never followed, and not
    # the entrance either: the lost timer runs, and the vehicle closes in on the entrance's estimate.
    for k in range(60):
        d = c.step(observation(3.5, right_m=-1.4), TEL, t + k / 30, frame_time_s=t + k / 30 - 0.12)
        if isinstance(d, Move):
            break
        assert isinstance(d, Velocity) and d.command.right_m_s > -0.05
    assert isinstance(d, Move) and 1.4 < k / 30 < 1.7 and c.outliers >= 40
    assert d.forward_m == pytest.approx(0.5, abs=0.02) and abs(d.right_m) < 0.01  # toward it, not the poster
    c.action_done(t + 3.0)
    assert c.phase is Phase.SEARCH
    # The entrance again: accepted at once.
    d = c.step(observation(3.0, right_m=0.02), TEL, t + 3.1, frame_time_s=t + 3.0)
    assert c.info.depth_m == pytest.approx(3.0, rel=0.02)


def sweep_until_move(c: PassageController, t: float, pos=(0.0, 0.0, -1.0), yaw: float = 0.0,
                     h: float = 1.0, dt: float = 0.05) -> tuple[Move | None, float, float]:
    """The search flown by a vehicle that follows its yaw and height commands, nothing seen, until it asks
    for a move (or ends); the move, the time and the yaw then."""
    while c.phase is Phase.SEARCH and t < 200.0:
        d = c.step(None, telemetry(t, position_ned_m=pos, yaw_rad=yaw, height_m=h), t)
        if isinstance(d, Move):
            return d, t, yaw
        if not isinstance(d, Velocity):
            break
        yaw += d.command.yaw_rate_rad_s * dt
        h -= d.command.down_m_s * dt
        t += dt
    return None, t, yaw


def test_a_search_without_any_sighting_never_advances_blind():
    # hard-7-36: a 0.5 m step along the start heading before the other heights raised the elevation of an
    # entrance 0.9 m above the camera out of the view the heights would have found it in
    c = started(Phase.SEARCH)
    move, t, _ = sweep_until_move(c, 2.05)
    assert move is None and c.phase is Phase.LAND and "SEARCH took longer" in c.outcome.reason
    assert t == pytest.approx(2.0 + CFG.timeouts.search_s, abs=0.1)
    assert c.closed_in_m == 0.0


def test_a_slow_search_flies_all_its_height_steps_and_outside_s_still_bounds_it():
    """rig-21-2 (a slow vertical loop, the camera tilted 5 deg up): the plan's last height step, 0.6 m down,
    came at 44 s and the search's 45 s cut it off.  A search still flying its height steps is not timed
    out; once they are flown it is (at once, past ``search_s``), and a vehicle that never reaches its
    height targets is given up on by ``timeouts.outside_s``."""
    from companion.control.search import HEIGHTS

    for pace, stuck in ((0.45, False), (0.0, True)):
        c = started(Phase.SEARCH)
        t, yaw, h, lowest, stage_at_45 = 2.05, 0.0, 1.77, 1.77, None
        while c.phase is Phase.SEARCH and t < 200.0:
            d = c.step(None, telemetry(t, position_ned_m=(0.0, 0.0, -h), yaw_rad=yaw, height_m=h), t)
            if not isinstance(d, Velocity):
                break
            if stage_at_45 is None and t > 2.0 + CFG.timeouts.search_s + 1.0:
                stage_at_45 = c.search.target.stage
            yaw += d.command.yaw_rate_rad_s * 0.05
            h -= pace * d.command.down_m_s * 0.05  # a vertical response at a fraction of the command
            lowest = min(lowest, h)
            t += 0.05
        assert c.phase is Phase.LAND and stage_at_45 == HEIGHTS
        if stuck:
            assert "outside_s = 75 s" in c.outcome.reason and t == pytest.approx(CFG.timeouts.outside_s + 2.0, abs=0.2)
        else:
            assert "SEARCH took longer" in c.outcome.reason and lowest < 1.77 - 0.55
            assert 2.0 + CFG.timeouts.search_s + 2.0 < t < CFG.timeouts.outside_s


def test_a_search_after_glimpses_advances_toward_their_estimate_after_its_first_swing():
    c = started(Phase.SEARCH)
    c.heights = None
    c.step(None, telemetry(2.05, height_m=1.0), 2.05)
    # two glimpses 3.6 m ahead, 0.5 m to the left, then missed (centred): searched for from there
    for k in range(2):
        c.step(observation(3.6, right_m=-0.5), telemetry(2.2 + k / 30, height_m=1.0), 2.2 + k / 30)
    assert c.phase is Phase.ALIGN and c.entry.sightings == 2
    c.step(None, telemetry(2.3, height_m=1.0), 2.3)
    back = c.step(None, telemetry(4.0, height_m=1.0), 4.0)
    assert isinstance(back, Move)   # lost far: the close-in moves first (0.5 m)
    c.action_done(5.5)
    move, t, yaw = sweep_until_move(c, 5.55, pos=(back.forward_m, back.right_m, -1.0))
    # the first narrow swing done (about 4 s), not every height: toward the estimate, stopping 2.1 m from it
    assert isinstance(move, Move) and c.search.target.stage == 1 and t - 5.5 < 8.0
    here = (back.forward_m, back.right_m)
    want = math.dist(here, (3.6, -0.5)) - c.settings.close_in_stop_m
    assert math.hypot(move.forward_m, move.right_m) == pytest.approx(min(0.5, want), abs=0.02)
    bearing = yaw + math.atan2(move.right_m, move.forward_m)
    assert bearing == pytest.approx(math.atan2(-0.5 - here[1], 3.6 - here[0]), abs=0.02)
    assert c.closed_in_m == pytest.approx(math.hypot(back.forward_m, back.right_m) + min(0.5, want), abs=0.03)


def test_exit_view_keeps_the_back_wall_margin_and_the_camera_offset():
    from companion.config import CameraMount
    from companion.control.inside import exit_view_m

    def view(forward_m: float) -> float:
        return exit_view_m(CFG.box, CFG.airframe, CFG.thresholds, CameraMount(offset_frd_m=(forward_m, 0.0, 0.0)))

    assert view(0.0) == pytest.approx(0.825, abs=1e-9)   # the middle of (D_t3, D_t4) = (0.70, 0.95) m
    assert view(0.05) == pytest.approx(0.875, abs=1e-9)  # a camera 5 cm ahead is 5 cm nearer the exit
    # 20 cm ahead: the back wall's margin decides (1.2 m - 1 cm wall - 12 cm airframe radius - 10 cm)
    assert view(0.20) == pytest.approx(1.2 - 0.01 - 0.17 / math.sqrt(2) - 0.1, abs=1e-9)


def test_exit_view_backs_off_where_the_camera_would_not_have_all_of_the_opening_in_view():
    from companion.config import Box, CameraModel, CameraMount, Window
    from companion.control.inside import VIEW_MARGIN_FRAC, exit_in_view_m, exit_view_m

    # the paper's camera (466 px, principal point 7 px right of the middle: the right side is the nearest the
    # frame's edge) has the 48 cm opening in view with 8 % of the frame clear from 0.57 m: the band's middle
    # (0.825 m) decides, as before
    paper = exit_in_view_m(CFG.camera, CFG.window, CameraMount())
    assert paper == pytest.approx(466.0 * 0.24 / (480 - 247.0 - VIEW_MARGIN_FRAC * 480), rel=1e-9)
    assert 0.57 < paper < 0.58
    assert exit_view_m(CFG.box, CFG.airframe, CFG.thresholds, CameraMount(), CFG.camera, CFG.window) == 0.825
    # a rig's camera (rig-31-0: 564 px, tilted down 7.5 deg, 1 cm above the body origin) and a 52 x 27 cm
    # opening: seen level from its height the opening's centre is 75 px above the principal point, so its
    # top is the nearest the frame's edge, and all of it is in view only from 0.96 m (at 0.825 m its top is
    # out: the flight never saw the whole exit, captured no reference and retraced into the box's edge)
    cam = CameraModel(fx=564.0, fy=566.74, cx=257.59, cy=177.93, width=480, height=360)
    mount = CameraMount(tilt_rad=math.radians(-7.5), offset_frd_m=(0.029, 0.0, -0.01))
    rig = Window(0.516, 0.273)
    need = exit_in_view_m(cam, rig, mount)
    v0 = 177.93 + 566.74 * math.tan(math.radians(-7.5))
    assert need == pytest.approx(566.74 * (0.1365 - 0.01) / (v0 - VIEW_MARGIN_FRAC * 360), rel=1e-9)
    assert 0.95 < need < 0.97
    top_px = v0 - 566.74 * (0.1365 - 0.01) / need  # where the opening's top lies from there
    assert top_px == pytest.approx(VIEW_MARGIN_FRAC * 360, abs=1e-6)
    big = Box(0.806, 0.806, 1.29)
    deepest = 1.29 - 0.01 - CFG.airframe.radius_m - 0.1
    assert exit_view_m(big, CFG.airframe, CFG.thresholds, mount, cam, rig) == pytest.approx(need + 0.029, abs=1e-9)
    assert need + 0.029 < deepest
    # never deeper than the back wall's margin; without the camera, the band's middle as before
    assert exit_view_m(CFG.box, CFG.airframe, CFG.thresholds, mount, cam, rig) == pytest.approx(
        1.2 - 0.01 - CFG.airframe.radius_m - 0.1, abs=1e-9)
    assert exit_view_m(big, CFG.airframe, CFG.thresholds, mount) == pytest.approx(0.825 + 0.029, abs=1e-9)
    # a camera tilted so far down that the opening's centre lies within the margin of the frame's top: no
    # distance fits it
    assert exit_in_view_m(cam, rig, CameraMount(tilt_rad=math.radians(-15.0))) == math.inf


def test_pinned_on_the_way_in_it_lands_and_pinned_in_the_turn_it_leaves_by_the_entry_path():
    c = started(Phase.ALIGN, 0.0)
    feed(c, observation(1.6), 3.0, 4.0)
    c.step(None, TEL, 4.0)
    t = 4.5
    while c.phase is Phase.ENTER:  # the odometry never moves: pinned on the entrance's edge
        d = c.step(None, TEL, t)
        t += 0.1
        assert t < 9.0
    assert isinstance(d, Land) and c.phase is Phase.LAND and "got nowhere for 3 s" in c.outcome.reason
    assert t - 4.5 == pytest.approx(3.0, abs=0.2)
    # pinned in the half turn (its heading stays put): out by the entry path
    c = started(Phase.ALIGN, 0.0)
    feed(c, observation(1.6), 3.0, 4.0)
    c.step(None, TEL, 4.0)
    turning, t, tel, _ = fly_tracked(c, TEL, 4.5)
    assert c.phase is Phase.TURN and turning.command.yaw_rate_rad_s > 1.0
    t0 = t
    while c.phase is Phase.TURN:
        d = c.step(None, tel, t)
        t += 0.1
        assert t < t0 + 5.0
    assert c.phase is Phase.RETRACE and isinstance(d, Velocity) and t - t0 == pytest.approx(3.0, abs=0.2)
    assert "the half turn got nowhere" in c._why_retrace
