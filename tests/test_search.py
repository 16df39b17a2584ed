"""Search order and the height window, on scripted telemetry."""

import math

import pytest

from companion.control.search import HeightWindow, SearchPattern, search_plan
from tests.scripted import telemetry

D = math.radians


def test_plan_starts_where_the_entrance_likely_is_and_swings_first_to_the_side_it_left_by():
    hw = HeightWindow.around(1.0, 0.3, 0.3, 0.8)
    plan = search_plan(D(40), 1.0, hw, expected_bearing_rad=D(-10), last_side=-1)
    yaws = [round(math.degrees(p.yaw_rad)) for p in plan]
    assert yaws[:4] == [-10, -35, 15, -10]   # prior first, a narrow swing, left first
    assert all(p.height_m is None for p in plan[:4])   # at the present height
    # then the same narrow swing at other heights, before any wider yaw
    levels = [p.height_m for p in plan[4:16]]
    assert levels[0] == pytest.approx(1.3) and [round(math.degrees(p.yaw_rad)) for p in plan[4:8]] == yaws[:4]
    assert {round(h, 2) for h in levels} == {1.3, 0.7, 1.6}
    assert all(abs(math.degrees(p.yaw_rad) + 10) <= 25.01 for p in plan[:16])
    # the wide sweeps last, back at the present height
    wide = plan[16:]
    assert all(p.height_m == pytest.approx(1.0) for p in wide)
    assert [round(math.degrees(p.yaw_rad)) for p in wide[:5]] == [-10, -60, 40, -100, 80]
    heights = [p.height_m for p in plan if p.height_m is not None]
    assert all(0.7 - 1e-9 <= h <= 1.8 for h in heights)


def test_height_window_keeps_the_floor_margin_and_the_start_height():
    low_start = HeightWindow.around(0.35, 0.3, 0.3, 0.8)
    assert low_start.low_m == pytest.approx(0.3)   # the floor margin wins over the start height - 0.3
    plan = search_plan(0.0, 0.35, low_start, None)
    assert min(p.height_m for p in plan if p.height_m is not None) >= 0.3 - 1e-9
    hw = HeightWindow.around(1.0, 0.3, 0.3, 0.8)
    assert hw.guard(0.2, 0.25) < 0            # under the floor margin: climb, whatever was asked
    assert hw.guard(0.2, 0.69) == 0.0         # under the window: no descending
    assert hw.guard(0.2, 1.0) == 0.2
    assert hw.guard(0.2, None) == 0.0         # no range reading: never descend blind
    assert hw.guard_move(0.5, 0.9) == pytest.approx(0.2)


def test_pattern_turns_toward_each_target_and_dwells_before_the_next():
    hw = HeightWindow.around(1.0, 0.3, 0.3, 0.8)
    plan = search_plan(0.0, 1.0, hw, expected_bearing_rad=D(30), last_side=1)
    p = SearchPattern(plan, hw, D(30), 0.2, dwell_s=0.5)
    cmd = p.command(telemetry(0.0, yaw_rad=0.0, height_m=1.0), 0.0)
    assert cmd.yaw_rate_rad_s == pytest.approx(D(30))  # toward the expected bearing first
    tel = telemetry(1.0, yaw_rad=D(30), height_m=1.0)
    assert p.command(tel, 1.0).yaw_rate_rad_s == 0.0 and p.index == 0      # dwelling
    assert p.command(tel, 1.6).yaw_rate_rad_s > 0 and p.index == 1         # on to 30 + 25 deg
    # Simulate the vehicle following it: the whole plan ends, within a bounded number of ticks.
    yaw, h, t = D(30), 1.0, 1.6
    for _ in range(20000):
        if p.done:
            break
        c = p.command(telemetry(t, yaw_rad=yaw, height_m=h), t)
        yaw += c.yaw_rate_rad_s * 0.05
        h -= c.down_m_s * 0.05
        assert h >= 0.7 - 0.02
        t += 0.05
    assert p.done and t < 120.0


def test_start_line_bounds_backing_off_behind_the_start():
    """Backing off never takes the vehicle more than ``behind_m`` behind where the search began, along the
    start heading (random-7-22: eight 0.4 m back-offs at 14-45 deg walked it 2.9 m into the wall behind)."""
    from companion.control.search import StartLine

    line = StartLine.at(telemetry(0.0, position_ned_m=(1.0, 2.0, -1.0), yaw_rad=0.0), behind_m=0.5)
    at = lambda n, e, yaw: telemetry(0.0, position_ned_m=(n, e, -1.0), yaw_rad=yaw)  # noqa: E731
    assert line.back_off_m(at(1.0, 2.0, 0.0), 0.4) == pytest.approx(0.4)       # at the start: the full move
    assert line.back_off_m(at(0.7, 2.0, 0.0), 0.4) == pytest.approx(0.2)       # 0.3 m behind: 0.2 m left
    assert line.back_off_m(at(0.5, 2.0, 0.0), 0.4) == pytest.approx(0.0)       # on the limit: none
    assert line.back_off_m(at(0.2, 2.0, 0.0), 0.4) == pytest.approx(0.0)       # beyond it (drift): none
    # yawed 60 deg, backing off 1 m loses 0.5 m of the start line: 0.2 m behind, 0.3 m left -> 0.6 m
    assert line.back_off_m(at(0.8, 2.0, math.radians(60)), 1.0) == pytest.approx(0.6)
    # sideways from the start (yaw 90 deg) or facing back toward it: backing off loses nothing
    assert line.back_off_m(at(0.5, 2.0, math.radians(90)), 0.4) == pytest.approx(0.4)
    assert line.back_off_m(at(0.5, 2.0, math.pi), 0.4) == pytest.approx(0.4)


def test_the_default_search_looks_0_6_m_below_a_high_start_within_the_search_time():
    """hard-7-81: a start 1.73 m up, 1.9 m from an entrance at 0.61 m, 31 deg below the view's centre (the
    camera sees 21 deg below it).  The plan's -0.6 m step is inside the plan's own window
    (``search_plan_below_start_m``; it was clamped onto -0.3 m when the plan had the moves' window, which
    ends 0.3 m below the start), and a vehicle that follows the
    pattern reaches it after the +-0.3 m and +0.6 m swings, at 37 s: within the search's 45 s (30 s
    before)."""
    from companion.config import Timeouts
    from companion.control.decisions import ControllerSettings

    s, to = ControllerSettings(), Timeouts()
    hw = HeightWindow.around(1.73, s.floor_margin_m, s.search_plan_below_start_m, s.search_above_start_m)
    plan = search_plan(0.0, 1.73, hw, None)
    levels = [round(p.height_m, 2) for p in plan if p.height_m is not None and p.stage == 1]
    assert sorted(set(levels)) == [1.13, 1.43, 2.03, 2.33]
    p = SearchPattern(plan, hw, s.search_yaw_rate_rad_s, s.search_vertical_m_s, s.search_dwell_s)
    yaw, h, t, reached = 0.0, 1.73, s.search_hold_s, None
    while not p.done and t < to.search_s:
        c = p.command(telemetry(t, yaw_rad=yaw, height_m=h), t)
        if reached is None and abs(h - 1.13) < 0.05:
            reached = t
        yaw += c.yaw_rate_rad_s * 0.05
        h -= c.down_m_s * 0.05
        t += 0.05
    assert reached is not None and reached < to.search_s - 5.0, reached


def test_the_search_holds_where_it_began_against_a_steady_drift():
    """An autopilot that holds a velocity, not a position, drifts with wind (a search of 40 s drifted
    0.9 m toward the box in a world of slow velocity loops, ``rig-21-0``).  The pattern holds the
    position the search began at (``Station``, on the odometry): a vehicle pushed at 5 cm/s while it flies
    the whole default plan (76 s) ends within 22 cm of its station (its 15 cm of slack and the P loop's
    7 cm; 3.8 m away without it), and the station's command points back along the level frame at any
    heading, clipped to its speed, and is nothing within the slack."""
    from companion.control.decisions import ControllerSettings
    from companion.control.search import Station

    s = ControllerSettings()
    hw = HeightWindow.around(1.2, s.floor_margin_m, s.search_plan_below_start_m, s.search_above_start_m)
    plan = search_plan(0.0, 1.2, hw, None)
    ends = {}
    for held in (True, False):
        station = Station(0.0, 0.0, s.search_station_gain_per_s, s.search_station_max_m_s,
                          s.search_station_slack_m) if held else None
        p = SearchPattern(plan, hw, s.search_yaw_rate_rad_s, s.search_vertical_m_s, s.search_dwell_s, station)
        n = e = yaw = 0.0
        h, t = 1.2, 0.0
        while not p.done and t < 200.0:
            c = p.command(telemetry(t, yaw_rad=yaw, height_m=h, position_ned_m=(n, e, -h)), t)
            # the body command rotated into NED, plus a steady drift of 5 cm/s to the north-east
            n += (c.forward_m_s * math.cos(yaw) - c.right_m_s * math.sin(yaw) + 0.035) * 0.05
            e += (c.forward_m_s * math.sin(yaw) + c.right_m_s * math.cos(yaw) + 0.035) * 0.05
            yaw += c.yaw_rate_rad_s * 0.05
            h -= c.down_m_s * 0.05
            t += 0.05
        assert p.done
        ends[held] = math.hypot(n, e)
    assert ends[True] < 0.23 and ends[False] > 3.0, ends
    st = Station(1.0, 0.0, 0.8, 0.15, 0.15)
    f, r = st.velocity(telemetry(0.0, yaw_rad=math.pi / 2, position_ned_m=(0.75, 0.0, -1.0)))
    assert f == pytest.approx(0.0, abs=1e-9) and r == pytest.approx(-0.08)  # facing east, north is to the left
    f, r = st.velocity(telemetry(0.0, yaw_rad=0.0, position_ned_m=(0.0, 0.0, -1.0)))
    assert (f, r) == (pytest.approx(0.15), pytest.approx(0.0))
    assert st.velocity(telemetry(0.0, yaw_rad=0.3, position_ned_m=(0.9, 0.05, -1.0))) == (0.0, 0.0)  # in the slack
