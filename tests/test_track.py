"""The controller's own straight move (companion.control.track): along the line, back onto it, done at the end."""

import math

import pytest

from companion.control.entry import rot_z2
from companion.control.track import MoveTracker, TrackGains, track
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
    assert s.right_m_s == pytest.approx(-1.2 * 0.05)  # back north: to the vehicle's left, facing east
    north, east = rot_z2(math.pi / 2, s.forward_m_s, s.right_m_s)
    assert north == pytest.approx(0.06) and east == pytest.approx(0.5)
    assert s.down_m_s == pytest.approx(1.2 * 0.03)
    far = track(start, end, (-0.5, 1.0, 0.0), math.pi / 2, GAINS)  # 50 cm off: at most 0.2 m/s back
    north, _ = rot_z2(math.pi / 2, far.forward_m_s, far.right_m_s)
    assert north == pytest.approx(0.2)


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
    the plane 0.65 m ahead 15.8 cm off the line; tracked, 11.7 cm, and it is back on the line sooner."""
    gust = lambda t: 0.35 if t < 2.0 else 0.0  # noqa: E731
    worst_p, plane_p, _, t_p = fly(pursuit, gust)
    worst_t, plane_t, p, t_t = fly(tracked(), gust)
    assert plane_p == pytest.approx(0.158, abs=0.005) and worst_p == pytest.approx(0.159, abs=0.005)
    assert plane_t == pytest.approx(0.117, abs=0.005) and worst_t == pytest.approx(0.122, abs=0.005)
    assert abs(p[0] - 1.25) <= 0.05 and abs(p[1]) < 0.01 and t_t < t_p


def test_in_a_steady_cross_wind_a_tracked_move_ends_where_a_move_to_the_end_point_never_does():
    """0.2 m/s of wind across the line all along (a velocity loop without integral action): the move to
    the end point circles 10 cm beside it and is not done after 12 s; the tracked one holds 8 cm off the
    line and is done in 5 s."""
    wind = lambda t: 0.2  # noqa: E731
    _, _, p_p, t_p = fly(pursuit, wind)
    worst_t, _, p_t, t_t = fly(tracked(), wind)
    assert t_p >= 12.0 and abs(p_p[1]) > 0.09
    assert t_t < 5.5 and worst_t < 0.09 and p_t[0] > 1.2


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
