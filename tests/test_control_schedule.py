"""Rate and latency scheduling, the alignment filter and the attitude history, on scripted numbers."""

import math

import pytest

from companion.control.estimate import AlignmentFilter, AttitudeHistory, RateEstimator, schedule
from companion.control.passage import PassageController
from companion.config import MissionConfig
from tests.scripted import observation, telemetry


def test_rate_estimator_measures_period_and_latency_robustly():
    r = RateEstimator()
    assert r.period_s == pytest.approx(1 / 30) and r.latency_s == pytest.approx(0.12)  # before any frame
    t = 0.0
    for k in range(20):
        t += 0.1 if k != 7 else 0.3  # 10 fps with one dropped pair of frames
        r.add(t, t + 0.2 + (0.2 if k == 9 else 0.0))  # 200 ms latency, one late delivery
    assert r.period_s == pytest.approx(0.1) and r.latency_s == pytest.approx(0.2)
    r.forget_gap()
    r.add(t + 5.0, t + 5.2)  # after a 5 s move: the gap is not a frame period
    assert r.period_s == pytest.approx(0.1)


@pytest.mark.parametrize("fps, latency_s", [(30, 0.05), (30, 0.25), (10, 0.1), (5, 0.25)])
def test_gains_keep_the_dead_time_phase_budget_and_slow_down_with_the_rate(fps, latency_s):
    s = schedule(1 / fps, latency_s, kp_y=0.68, kp_z=1.06, kp_yaw_per_rad=0.34, boost=2.0)
    dead = latency_s + 0.5 / fps
    assert s.dead_time_s == pytest.approx(dead)
    for kp, scale in ((0.68, s.gain_scale_y), (1.06, s.gain_scale_z)):
        assert 0 < scale <= 2.0
        assert kp * scale * dead <= 0.35 + 1e-9   # the phase budget of the dead time
    assert s.settle_s >= 3 / fps - 1e-9          # "aligned" always spans several frames
    assert s.filter_tau_s >= 2 / fps - 1e-9
    assert s.approach_gain_per_s * dead <= 0.35 + 1e-9


def test_schedule_numbers_at_the_ends_of_the_range():
    fast = schedule(1 / 30, 0.05, 0.68, 1.06, 0.34, boost=2.0)
    slow = schedule(1 / 5, 0.25, 0.68, 1.06, 0.34, boost=2.0)
    assert fast.gain_scale_y == 2.0 and fast.gain_scale_z == 2.0  # room for twice the paper's gains
    assert slow.gain_scale_y == pytest.approx(0.35 / (0.68 * 0.35))   # 1.47: k_y = 1.0 (m/s)/m
    assert slow.gain_scale_z == pytest.approx(0.35 / (1.06 * 0.35))   # 0.94: below the paper's k_z
    assert slow.settle_s == pytest.approx(0.6) and fast.settle_s == pytest.approx(0.15)
    assert slow.approach_gain_per_s == pytest.approx(1.0) and fast.approach_gain_per_s == pytest.approx(1.0)
    with pytest.raises(ValueError):
        schedule(0.0, 0.1, 0.68, 1.06, 0.34)


def test_controller_schedules_from_the_frames_it_is_given():
    c = PassageController(MissionConfig())
    c.step(None, telemetry(0.0), 0.0)
    c.action_done(2.0)
    t = 2.0
    for _ in range(12):  # 5 fps, 250 ms old
        c.step(observation(3.0), telemetry(t), t, frame_time_s=t - 0.25)
        t += 0.2
    s = c.schedule
    assert s.rate_hz == pytest.approx(5.0) and s.latency_s == pytest.approx(0.25)
    assert c.pid_z.gains.kp == pytest.approx(1.06 * s.gain_scale_z)
    assert c.pid_z.gains.kp * s.dead_time_s == pytest.approx(0.35)


def test_filter_rejects_a_lone_outlier_and_follows_a_real_jump():
    f = AlignmentFilter()
    for k in range(10):
        f.update(0.0, 0.0, 0.0, 1.6, k * 0.033, 0.1)
    assert not f.plausible(-1.7, -0.8, 4.2, 0.34)   # a distractor 4 m away: not the entrance
    assert f.value.depth_m == pytest.approx(1.6)
    for k in range(3):
        assert not f.plausible(0.4, 0.0, 1.6, 0.37 + 0.033 * k)
    assert f.plausible(0.4, 0.0, 1.6, 0.5)          # the fifth in a row: the track was wrong, start again


def test_filter_trend_blocks_aligned_while_the_error_still_moves():
    sched = schedule(1 / 10, 0.2, 0.68, 1.06, 0.34)
    f = AlignmentFilter()
    t, y = 0.0, 0.04
    results = []
    while t < 3.0:
        y = max(0.0, y - 0.02 * 0.1)   # error shrinking at 2 cm/s
        f.update(y, 0.0, 0.0, 1.6, t, sched.filter_tau_s)
        results.append((t, y, f.aligned(t, (0.015, 0.015, 6.0), (1.55, 1.65), sched)))
        t += 0.1
    first = next(r for r in results if r[2])
    assert first[1] < 0.015                      # inside the threshold
    # not as soon as the error crossed 1.5 cm: the trend said it was still moving, and it must settle
    crossed = next(r for r in results if r[1] < 0.015)
    assert first[0] >= crossed[0] + sched.settle_s - 1e-9


def test_attitude_history_levels_a_frame_with_the_attitude_it_was_exposed_at():
    h = AttitudeHistory()
    for k in range(50):
        t = k * 0.02
        h.add(t, 0.0, math.radians(10.0) * (t >= 0.5))  # the vehicle pitches at 0.5 s
    assert h.at(0.3, (9.0, 9.0)) == (0.0, 0.0)
    assert h.at(0.9, (9.0, 9.0))[1] == pytest.approx(math.radians(10.0))
    assert h.at(5.0, (1.0, 2.0)) == (1.0, 2.0)  # outside the history: the caller's default
    fresh = AttitudeHistory()
    fresh.add(math.nan, 1.0)  # a row without a time is left out, and does not block the ones after it
    fresh.add(0.1, 2.0)
    assert fresh.at(0.1, (9.0,)) == (2.0,)


def test_attitude_history_does_not_interpolate_across_an_action():
    h = AttitudeHistory(max_gap_s=0.5)
    h.add(0.0, 0.0)
    h.add(0.1, 1.0)
    h.add(0.9, 5.0)  # a move ran from 0.1 s to 0.9 s: nothing is known of the pose in between
    assert h.at(0.05, (9.0,)) == pytest.approx((0.5,))
    assert h.at(0.5, (9.0,)) == (9.0,)


def test_exposure_pose_is_the_pose_the_frame_was_exposed_at():
    from companion.config import MissionConfig
    from companion.control.passage import PassageController
    from tests.scripted import telemetry

    c = PassageController(MissionConfig())
    # flying north at 0.5 m/s, yawing at 0.2 rad/s, telemetry every 50 ms
    for k in range(9):  # the telemetry step() was given (it records each)
        t = 0.05 * k
        c.attitude.add_pose(telemetry(t, position_ned_m=(0.5 * t, 0.0, -1.0), yaw_rad=0.2 * t))
    now = telemetry(0.5, position_ned_m=(0.25, 0.0, -1.0), yaw_rad=0.1)
    at = c.exposure_pose(0.3, now)  # a frame exposed 200 ms ago
    assert at.position_ned_m == pytest.approx((0.15, 0.0, -1.0))
    assert at.yaw_rad == pytest.approx(0.06)
    assert at.time_s == now.time_s  # the rest is the telemetry of now
    assert c.exposure_pose(-2.0, now) is now  # before the history: the pose of now
    # between the last recorded row (0.40 s) and now: interpolated toward now, which is not recorded
    assert c.exposure_pose(0.45, now).position_ned_m == pytest.approx((0.225, 0.0, -1.0))
    assert c.attitude.at(0.45, (None,)) == (None,)


def test_a_frame_between_ticks_is_levelled_with_the_backend_s_rows_not_the_ticks_line():
    """At 5 fps the ticks are 200 ms apart; a vehicle that pitched 4 degrees nose down just after a tick
    (its attitude settles in 60 ms) has that pitch at a frame exposed 80 ms before the next tick: the
    straight line between the two ticks' rows says 2.3 degrees, the backend's 100 Hz rows 3.5."""
    from companion.config import MissionConfig
    from companion.control.passage import PassageController
    from tests.scripted import telemetry

    def pitch(t: float) -> float:
        return 0.0 if t <= 0.0 else math.radians(-4.0) * (1.0 - math.exp(-t / 0.06))

    ticks, tl = PassageController(MissionConfig()), PassageController(MissionConfig())
    for c in (ticks, tl):
        c.attitude.add_pose(telemetry(0.0, pitch_rad=pitch(0.0)))
    tl.record_telemetry(telemetry(0.01 * k, pitch_rad=pitch(0.01 * k)) for k in range(1, 20))
    now = telemetry(0.2, pitch_rad=pitch(0.2))
    assert math.degrees(ticks.exposure_pose(0.12, now).pitch_rad) == pytest.approx(-2.31, abs=0.02)
    assert math.degrees(tl.exposure_pose(0.12, now).pitch_rad) == pytest.approx(-3.46, abs=0.05)
    assert math.degrees(pitch(0.12)) == pytest.approx(-3.46, abs=0.01)
    tl.record_telemetry([telemetry(math.nan)])  # a row without a time is left out
    assert math.degrees(tl.exposure_pose(0.12, now).pitch_rad) == pytest.approx(-3.46, abs=0.05)


def test_relaxed_limits_keep_the_paper_s_for_the_patience_then_grow_to_the_cap():
    from companion.control.estimate import relaxed
    lim, band = (0.015, 0.015, 6.0), (1.55, 1.65)
    assert relaxed(lim, band, 19.0, 20.0, 20.0, 2.0) == (lim, pytest.approx(band))
    (y, z, psi), (lo, hi) = relaxed(lim, band, 30.0, 20.0, 20.0, 2.0)
    assert (y, z, psi) == pytest.approx((0.0225, 0.0225, 6.0)) and (lo, hi) == pytest.approx((1.525, 1.675))
    assert relaxed(lim, band, 99.0, 20.0, 20.0, 2.0)[0][:2] == pytest.approx((0.03, 0.03))
