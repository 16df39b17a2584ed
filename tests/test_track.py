"""The controller's own straight move (companion.control.track): along the line, back onto it, done at the end."""

import math

import pytest

from companion.control.entry import rot_z2
from companion.control.track import RECENTRE_MAX_S, TURN_PAUSE_MAX_S, MoveTracker, TrackGains, TurnInPlace, track
from companion.errors import InvalidArgument

GAINS = TrackGains(0.5)


def test_on_the_line_it_flies_along_it_and_slows_into_the_end():
    start, end = (0.0, 0.0, -1.0), (2.0, 0.0, -1.0)
    s = track(start, end, (0.5, 0.0, -1.0), 0.0, GAINS)
    assert (s.forward_m_s, s.right_m_s, s.down_m_s) == pytest.approx((0.5, 0.0, 0.0))
    assert s.left_m == pytest.approx(1.5) and s.off_m == pytest.approx(0.0)
    near = track(start, end, (1.75, 0.0, -1.0), 0.0, GAINS)  # 25 cm left: P 1 /s
    assert near.forward_m_s == pytest.approx(0.25)
    past = track(start, end, (2.05, 0.0, -1.0), 0.0, GAINS)  # overshot: back
    assert past.forward_m_s == pytest.approx(-0.05) and past.left_m == pytest.approx(-0.05)
    with pytest.raises(InvalidArgument):
        track(start, start, (0.0, 0.0, -1.0), 0.0, GAINS)


def test_off_the_line_it_steers_back_in_proportion_clipped_at_any_heading():
    start, end = (0.0, 0.0, 0.0), (0.0, 2.0, 0.0)  # the line runs east
    # 5 cm south of it and 3 cm above it, facing east
    s = track(start, end, (-0.05, 1.0, -0.03), math.pi / 2, GAINS)
    assert s.off_m == pytest.approx(math.hypot(0.05, 0.03))
    assert s.forward_m_s == pytest.approx(0.5)
    assert s.right_m_s == pytest.approx(-2.4 * 0.05)  # back north: to the vehicle's left, facing east
    north, east = rot_z2(math.pi / 2, s.forward_m_s, s.right_m_s)
    assert north == pytest.approx(0.12) and east == pytest.approx(0.5)
    assert s.down_m_s == pytest.approx(2.4 * 0.03)
    # damped on the measured velocity across the line (not along it): drifting on south at 4 cm/s while
    # moving east at 0.5 m/s, half of the 4 cm/s more back north
    moving = track(start, end, (-0.05, 1.0, -0.03), math.pi / 2, GAINS, (-0.04, 0.5, 0.0))
    north, east = rot_z2(math.pi / 2, moving.forward_m_s, moving.right_m_s)
    assert north == pytest.approx(0.12 + 0.5 * 0.04) and east == pytest.approx(0.5)
    assert moving.down_m_s == pytest.approx(2.4 * 0.03)
    far = track(start, end, (-0.5, 1.0, 0.0), math.pi / 2, GAINS)  # 50 cm off: at most 0.2 m/s back
    north, _ = rot_z2(math.pi / 2, far.forward_m_s, far.right_m_s)
    assert north == pytest.approx(0.2)
    both = track(start, end, (-0.08, 1.0, -0.06), math.pi / 2, GAINS)  # the clip on the whole of it
    north, _ = rot_z2(math.pi / 2, both.forward_m_s, both.right_m_s)
    assert math.hypot(north, both.down_m_s) == pytest.approx(0.2)
    assert north / both.down_m_s == pytest.approx(0.08 / 0.06)
    with pytest.raises(InvalidArgument):
        TrackGains(0.5, cross_damping=-0.1)


def fly(steer, gust, tau_s=0.62, dt=0.02, t_end=12.0):
    """A vehicle whose velocity loop follows the command with a first-order lag ``tau_s`` while the air's
    drag (0.8 /s) pulls it toward the gust's velocity ``gust(t)`` (east), from the origin:
    ``steer(position, velocity)`` is the command (north, east, down) and whether the move is done.  The
    largest offset from the line (east), the offset where it crosses north = 0.65 m (an entrance plane
    0.65 m ahead), where it ends and when."""
    p, v = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
    worst, at_plane, t = 0.0, None, 0.0
    while t < t_end:
        cmd, done = steer(tuple(p), tuple(v))
        if done:
            break
        g = (0.0, gust(t), 0.0)
        for i in range(3):
            v[i] += ((cmd[i] - v[i]) / tau_s + 0.8 * (g[i] - v[i])) * dt
        p = [p[i] + v[i] * dt for i in range(3)]
        if at_plane is None and p[0] >= 0.65:
            at_plane = p[1]
        worst = max(worst, abs(p[1]))
        t += dt
    return worst, at_plane, p, t


END = (1.25, 0.0, 0.0)


def pursuit(p, v):
    """A move that steers at its end point, as the SITL's autopilot does for a 0.62 s vehicle (kp 1.5 and
    decel 0.6 scaled by 0.4 / 0.62, sitl.dynamics.Autopilot)."""
    e = [END[i] - p[i] for i in range(3)]
    d = math.sqrt(sum(c * c for c in e))
    vv = min(0.5, 0.97 * d, math.sqrt(2.0 * 0.39 * d))
    return [c / d * vv for c in e], d < 0.03 and math.sqrt(sum(c * c for c in v)) < 0.1


def tracked():
    tracker = MoveTracker((0.0, 0.0, 0.0), END, GAINS)

    def steer(p, v):
        s = tracker.step(p, 0.0, v)
        return (s.forward_m_s, s.right_m_s, s.down_m_s), tracker.done

    return steer


def test_a_gust_across_the_line_pushes_a_tracked_move_off_less_than_a_move_to_the_end_point():
    """A 1.25 m move at 0.5 m/s on a 0.62 s velocity loop, 0.35 m/s of gust across it for its first 2 s
    (rig-23-15's swing into the entrance's side was 13 cm): steering at the end point, the vehicle crosses
    the plane 0.65 m ahead 15.8 cm off the line; tracked, 6.0 cm (11.7 cm with the undamped 1.2 /s of
    before), and it is back on the line sooner."""
    gust = lambda t: 0.35 if t < 2.0 else 0.0  # noqa: E731
    worst_p, plane_p, _, t_p = fly(pursuit, gust)
    worst_t, plane_t, p, t_t = fly(tracked(), gust)
    assert plane_p == pytest.approx(0.158, abs=0.005) and worst_p == pytest.approx(0.159, abs=0.005)
    assert plane_t == pytest.approx(0.060, abs=0.005) and worst_t == pytest.approx(0.071, abs=0.005)
    assert abs(p[0] - 1.25) <= 0.05 and abs(p[1]) < 0.01 and t_t < t_p


def test_in_a_steady_cross_wind_a_tracked_move_ends_where_a_move_to_the_end_point_never_does():
    """0.2 m/s of wind across the line all along (a velocity loop without integral action): the move to
    the end point circles 10 cm beside it and is not done after 12 s; the tracked one holds 4 cm off the
    line (8 cm with the undamped 1.2 /s of before) and is done in 5 s."""
    wind = lambda t: 0.2  # noqa: E731
    _, _, p_p, t_p = fly(pursuit, wind)
    worst_t, _, p_t, t_t = fly(tracked(), wind)
    assert t_p >= 12.0 and abs(p_p[1]) > 0.09
    assert t_t < 5.5 and worst_t < 0.045 and p_t[0] > 1.2


def test_the_move_is_done_near_its_end_or_past_it_wherever_it_is_across_the_line_once_slow_along_it():
    tr = MoveTracker((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), GAINS)
    tr.step((0.9, 0.0, 0.0), 0.0, (0.1, 0.0, 0.0))
    assert not tr.done
    tr.step((0.96, 0.08, 0.0), 0.0, (0.3, 0.0, 0.0))  # 4 cm short, still at 0.3 m/s
    assert not tr.done
    tr.step((0.96, 0.08, 0.0), 0.0, (0.1, 0.2, 0.0))  # 8 cm aside, swinging across (the box's turbulence)
    assert tr.done
    past = MoveTracker((0.0, 0.0, 0.0), (0.0, 1.0, 0.0), GAINS)  # east; the vehicle facing north
    past.step((0.0, 1.2, 0.0), 0.0, (0.0, 0.1, 0.0))
    assert past.done
    turned = MoveTracker((0.0, 0.0, 0.0), (0.0, 1.0, 0.0), GAINS)  # facing east, moving at 0.3 m/s east
    turned.step((0.0, 1.0, 0.0), math.pi / 2, (0.3, 0.0, 0.0))
    assert not turned.done


def turn(yaw0=0.0, point=(1.0, 0.0, -1.0), start=(1.0, 0.0, -1.0), stuck=False, dt=1 / 30, lag_s=0.0):
    """Fly a TurnInPlace on a vehicle that does what it is told (its yaw rate after a first-order lag of
    ``lag_s``; ``stuck``: pinned where it starts): (the turner, the ticks as (t, distance from the point, yaw
    rate commanded, heading turned, yaw rate), the end position and heading)."""
    t_in = TurnInPlace(point, math.pi, math.radians(90), 1.5, 0.3, 0.03, 0.0)
    p, yaw, rate, t, ticks, v = list(start), yaw0, 0.0, 0.0, [], (0.0, 0.0, 0.0)
    while not t_in.done:
        assert t < 20.0, "the turn never ended"
        cmd = t_in.step(tuple(p), math.remainder(yaw, 2 * math.pi), v, t)
        ticks.append((t, math.dist(p, point), cmd.yaw_rate_rad_s, yaw - yaw0, rate))
        if not stuck:
            v = (cmd.forward_m_s, cmd.right_m_s, cmd.down_m_s)
            n, e = rot_z2(yaw, cmd.forward_m_s, cmd.right_m_s)
            p = [p[0] + n * dt, p[1] + e * dt, p[2] + cmd.down_m_s * dt]
        rate += (cmd.yaw_rate_rad_s - rate) * (1.0 if lag_s == 0 else min(1.0, dt / lag_s))
        yaw += rate * dt
        t += dt
    return t_in, ticks, p, yaw


def test_a_turn_in_place_is_half_round_held_on_its_point_whichever_way_the_heading_wraps():
    for yaw0 in (0.0, math.radians(170.0), -math.radians(100.0)):
        t_in, ticks, p, yaw = turn(yaw0, start=(1.01, 0.02, -1.0))  # 2.2 cm off: round at once
        assert ticks[0][2] == pytest.approx(math.radians(90))
        assert t_in.turned_rad == pytest.approx(math.pi, abs=math.radians(2.0))
        assert abs(math.remainder(yaw - yaw0 - math.pi, 2 * math.pi)) < math.radians(2.0)
        assert math.dist(p, (1.0, 0.0, -1.0)) < 0.005  # closed on the point while turning (P 1.5 /s)
        assert ticks[-1][0] < 3.5  # pi at 90 deg/s, P 2 /s on the last 45 deg


def test_a_turn_in_place_gets_back_onto_its_point_first_and_at_most_for_a_while():
    t_in, ticks, _, _ = turn(start=(1.0, 0.06, -1.02))  # 6.3 cm off (over 3 cm): back first
    first = next(k for k, r in enumerate(ticks) if r[2] != 0.0)
    assert ticks[first][1] <= 0.67 * 0.03 + 1e-9 < ticks[first - 1][1]  # round once within 2 cm
    assert ticks[first][0] < 1.5
    # pinned 6 cm off (against a wall, say): it turns after RECENTRE_MAX_S and TURN_PAUSE_MAX_S whatever
    t_in, ticks, _, _ = turn(start=(1.0, 0.06, -1.0), stuck=True)
    first = next(k for k, r in enumerate(ticks) if r[2] != 0.0)
    assert ticks[first][0] == pytest.approx(RECENTRE_MAX_S + TURN_PAUSE_MAX_S, abs=2 / 30 + 1e-9)
    assert t_in.turned_rad == pytest.approx(math.pi, abs=math.radians(2.0))


def test_a_turn_in_place_waits_while_pushed_off_its_point():
    # a gust pushes the vehicle 12 cm/s sideways (east) from 0.5 s to 1.5 s into the turn: the turn stops
    # beyond 4.5 cm, goes on once back within 3 cm
    t_in = TurnInPlace((0.0, 0.0, -1.0), math.pi, math.radians(90), 1.5, 0.3, 0.03, 0.0)
    p, yaw, t, paused_at, v = [0.0, 0.0, -1.0], 0.0, 0.0, [], (0.0, 0.0, 0.0)
    while not t_in.done:
        assert t < 20.0
        cmd = t_in.step(tuple(p), math.remainder(yaw, 2 * math.pi), v, t)
        if t_in.paused:
            paused_at.append((t, math.dist(p, (0.0, 0.0, -1.0))))
            assert cmd.yaw_rate_rad_s == 0.0
        gust = 0.12 if 0.5 <= t < 1.5 else 0.0
        n, e = rot_z2(yaw, cmd.forward_m_s, cmd.right_m_s)
        e += gust
        v = (*rot_z2(-yaw, n, e), 0.0)  # measured: what it was told and the gust
        p = [p[0] + n / 30, p[1] + e / 30, p[2]]
        yaw += cmd.yaw_rate_rad_s / 30
        t += 1 / 30
    assert paused_at and paused_at[0][1] > 0.045 and min(d for _, d in paused_at) > 0.03
    assert t_in.turned_rad == pytest.approx(math.pi, abs=math.radians(2.0))


def test_a_turn_in_place_holds_its_point_damped_on_the_measured_velocity(monkeypatch):
    # a 0.62 s velocity loop, 6.5 cm off the point and coming back at 10 cm/s (rig-25-61): P alone swings it
    # 1.7 cm past the point, the hold damped on the measured velocity 0.3 cm
    def swing_past_m() -> float:
        t_in = TurnInPlace((0.0, 0.0, -1.0), math.pi, math.radians(90), 1.5, 0.3, 0.03, 0.0)
        p, vel, yaw, t, least = [0.0, 0.065, -1.0], [0.0, -0.10], 0.0, 0.0, 0.0
        while not t_in.done:
            assert t < 15.0
            cmd = t_in.step(tuple(p), math.remainder(yaw, 2 * math.pi), (*rot_z2(-yaw, *vel), 0.0), t)
            n, e = rot_z2(yaw, cmd.forward_m_s, cmd.right_m_s)
            vel = [vel[0] + (n - vel[0]) / (30 * 0.62), vel[1] + (e - vel[1]) / (30 * 0.62)]
            p = [p[0] + vel[0] / 30, p[1] + vel[1] / 30, p[2]]
            yaw += cmd.yaw_rate_rad_s / 30
            t += 1 / 30
            least = min(least, p[1])
        return -least

    assert swing_past_m() == pytest.approx(0.003, abs=0.001)
    monkeypatch.setattr("companion.control.track.HOLD_DAMPING", 0.0)
    assert swing_past_m() == pytest.approx(0.017, abs=0.001)


def test_a_turn_in_place_is_done_only_once_the_heading_has_stopped_there():
    # a yaw that lags its command by 0.25 s swings past the end: done once slow within 2 deg, not on the
    # first pass through it
    t_in, ticks, _, yaw = turn(lag_s=0.25)
    near = [k for k, tick in enumerate(ticks) if abs(tick[3] - math.pi) < math.radians(2.0)]
    assert ticks[near[0]][4] > math.radians(20.0) and len(near) > 5  # through the end at 20 deg/s: on
    assert abs(math.remainder(yaw - math.pi, 2 * math.pi)) < math.radians(2.0)
    assert abs(ticks[-1][4]) < 0.15
    with pytest.raises(InvalidArgument):
        TurnInPlace((0.0, 0.0, 0.0), math.pi, 0.0, 1.5, 0.3, 0.03, 0.0)


def test_held_back_short_of_the_opening_while_far_off_the_line():
    start, end = (0.0, 0.0, -1.0), (2.0, 0.0, -1.0)  # the opening's plane 0.7 m before the end
    gains = TrackGains(0.5, hold_back_m=(0.06, 0.09), hold_back_left_m=0.7)
    speeds = [track(start, end, (0.5, y, -1.0), 0.0, gains).forward_m_s for y in (0.03, 0.06, 0.075, 0.09, 0.12)]
    assert speeds == pytest.approx([0.5, 0.5, 0.25, 0.0, 0.0])
    side = track(start, end, (0.5, 0.12, -1.0), 0.0, gains)
    assert side.right_m_s == pytest.approx(-0.2)  # still back onto the line meanwhile, at most 0.2 m/s
    # past the plane (under 0.7 m left) it goes on, whatever the offset
    assert track(start, end, (1.5, 0.12, -1.0), 0.0, gains).forward_m_s == pytest.approx(0.5)
    with pytest.raises(InvalidArgument):
        TrackGains(0.5, hold_back_m=(0.09, 0.06))


def test_a_move_or_a_turn_that_gets_nowhere_is_stalled_and_one_held_back_is_not():
    # pinned 1 m short of its end (against the entrance's edge, say): stalled after 3 s of commands
    m = MoveTracker((0.0, 0.0, -1.0), (2.0, 0.0, -1.0), TrackGains(0.5))
    t = 0.0
    while t < 2.9:
        m.step((1.0, 0.0, -1.0), 0.0, (0.0, 0.0, 0.0), t)
        assert not m.headway.stalled
        t += 0.1
    m.step((1.0, 0.0, -1.0), 0.0, (0.0, 0.0, 0.0), 3.05)
    assert m.headway.stalled
    # moving along at 0.2 m/s: never
    m = MoveTracker((0.0, 0.0, -1.0), (2.0, 0.0, -1.0), TrackGains(0.5))
    for k in range(60):
        m.step((0.2 * k * 0.1, 0.0, -1.0), 0.0, (0.2, 0.0, 0.0), k * 0.1)
    assert not m.headway.stalled
    # held back short of the opening, far off the line, for 10 s: not commanded along, not stalled
    held = MoveTracker((0.0, 0.0, -1.0), (2.0, 0.0, -1.0), TrackGains(0.5, hold_back_m=(0.06, 0.09),
                                                                       hold_back_left_m=0.7))
    for k in range(100):
        held.step((0.5, 0.1, -1.0), 0.0, (0.0, 0.0, 0.0), k * 0.1)
    assert not held.headway.stalled
    # held 11 cm short of its end by a head wind (0.11 m/s commanded) after the airframe is out of the box
    # (less than ``arrive_left_m`` left): arrived, not stalled; without it, stalled
    for arrive, done in ((0.5, True), (0.0, False)):
        m = MoveTracker((0.0, 0.0, -1.0), (2.0, 0.0, -1.0), TrackGains(0.5), arrive_left_m=arrive)
        k = 0
        while not (m.done or m.headway.stalled):
            m.step((1.89, 0.0, -1.0), 0.0, (0.0, 0.0, 0.0), k * 0.1)
            k += 1
        assert (m.done, m.headway.stalled) == (done, not done) and 3.0 <= (k - 1) * 0.1 < 3.2
    # a turn whose heading stays put while told to turn at 90 deg/s
    t_in = TurnInPlace((0.0, 0.0, -1.0), math.pi, math.radians(90), 1.5, 0.3, 0.03, 0.0)
    k = 0
    while not t_in.headway.stalled:
        t_in.step((0.0, 0.0, -1.0), 0.0, (0.0, 0.0, 0.0), k * 0.1)
        k += 1
        assert k < 40
    assert 3.0 <= (k - 1) * 0.1 < 3.2


def test_a_turn_pinned_short_of_its_heading_is_stalled_or_has_arrived():
    """rig-28-31: the retrace's square-up turn, pinned in the box's back corner 2.7 deg short of its heading,
    told about 0.09 rad/s by the turn's P (under the 0.3 rad/s a stall once had to be told) for 28 s until the
    retrace timed out.  Now stalled by the end of the first 3 s window after it stopped (6 s from the start,
    the first window saw it turn 16.5 deg); with less than ``arrive_left_rad`` left, arrived instead."""
    for arrive, done in ((math.radians(3.0), True), (0.0, False)):
        t_in = TurnInPlace((0.0, 0.0, -1.0), math.radians(19.2), math.radians(90), 1.5, 0.3, 0.03, 0.0,
                           arrive_left_rad=arrive)
        yaw, k = 0.0, 0
        while not (t_in.done or t_in.headway.stalled):
            cmd = t_in.step((0.0, 0.0, -1.0), yaw, (0.0, 0.0, 0.0), k * 0.1)
            yaw = min(math.radians(16.5), yaw + cmd.yaw_rate_rad_s * 0.1)  # the corner stops it at 16.5 deg
            k += 1
            assert k < 100
        assert (t_in.done, t_in.headway.stalled) == (done, not done)
        assert 6.0 <= (k - 1) * 0.1 <= 6.2
    # a turn finishing freely on its P is neither
    t_in = TurnInPlace((0.0, 0.0, -1.0), math.radians(19.2), math.radians(90), 1.5, 0.3, 0.03, 0.0,
                       arrive_left_rad=math.radians(3.0))
    yaw, k = 0.0, 0
    while not t_in.done:
        cmd = t_in.step((0.0, 0.0, -1.0), yaw, (0.0, 0.0, 0.0), k * 0.1)
        yaw += cmd.yaw_rate_rad_s * 0.1
        k += 1
        assert k < 100 and not t_in.headway.stalled
    assert abs(yaw - math.radians(19.2)) < math.radians(2.0)
