"""Vehicle dynamics: inner-loop step responses, limits, odometry drift, moves by odometry, determinism."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from sitl.dynamics import Mode, wrap
from sitl.scenarios import (
    AeroConfig,
    BoxPlacement,
    OdometryConfig,
    RoomConfig,
    Scenario,
    StartPose,
    WindConfig,
)
from sitl.world import World

#: A big room with the box far away: free flight for the dynamics tests.  Perfect odometry, still air.
FREE = Scenario(name="free", seed=11, start=StartPose((0.0, 0.0, -1.5)),
                room=RoomConfig(x_min_m=-10.0, x_max_m=40.0, half_width_m=15.0, height_m=5.0),
                box=BoxPlacement(front_x_m=35.0), odometry=OdometryConfig(enabled=False),
                wind=WindConfig(gust_std_m_s=0.0), aero=AeroConfig(box_turbulence=False))


def hovering(sc: Scenario = FREE, settle_s: float = 1.5) -> World:
    w = World(sc, render=False)
    w.takeoff()
    assert w.run_until(lambda: w.autopilot.done, 10.0)
    w.run_for(settle_s)
    return w


def step_response(w: World, sp: tuple[float, float, float, float], signal, duration_s: float):
    w.command_velocity(*sp, timeout_s=1e9)
    t0 = w.time_s
    out = []
    while w.time_s < t0 + duration_s - 1e-9:
        w.step()
        out.append((w.time_s - t0, signal(w)))
    return np.array(out)


def metrics(resp: np.ndarray, target: float, start: float = 0.0):
    t, y = resp[:, 0], (resp[:, 1] - start) / (target - start)
    t63 = float(t[np.argmax(y >= 0.63)])
    overshoot = float(y.max() - 1.0)
    outside = np.nonzero(np.abs(y - 1.0) > 0.02)[0]
    settle = float(t[outside[-1]]) if len(outside) else 0.0
    return t63, overshoot, settle, float(y[-1])


def forward_speed(w: World) -> float:
    p = w.pose()
    c, s = math.cos(p.yaw_rad), math.sin(p.yaw_rad)
    return c * p.velocity_ned_m_s[0] + s * p.velocity_ned_m_s[1]


def test_takeoff_climbs_to_the_start_height():
    w = World(FREE, render=False)
    assert w.autopilot.mode is Mode.OFF and w.pose().position_ned_m[2] == pytest.approx(-0.025, abs=1e-3)
    w.takeoff()
    assert w.run_until(lambda: w.autopilot.done, 10.0)
    assert w.time_s < 4.0
    w.run_for(1.0)
    assert w.pose().position_ned_m[2] == pytest.approx(-1.5, abs=0.03)
    assert w.autopilot.mode is Mode.HOLD


def test_forward_velocity_step_response():
    w = hovering()
    v0 = forward_speed(w)
    resp = step_response(w, (0.3, 0.0, 0.0, 0.0), forward_speed, 4.0)
    t63, over, settle, final = metrics(resp, 0.3, v0)
    tau = FREE.vehicle.velocity_time_constant_s
    print(f"forward 0.3 m/s step: t63 {t63:.3f} s (tau {tau} s), overshoot {over * 100:.2f} %, "
          f"2 % settling {settle:.2f} s, final {final:.4f}")
    assert tau * 0.85 <= t63 <= tau * 1.3
    assert over < 0.03
    assert settle < 2.0
    assert final == pytest.approx(1.0, abs=0.01)
    # the tilt that produced it: nose down, a few degrees
    assert -10.0 < math.degrees(min(p for p in [w.pose().pitch_rad])) < 1.0


def test_lateral_and_vertical_steps():
    w = hovering()
    right = lambda w: (lambda p: -math.sin(p.yaw_rad) * p.velocity_ned_m_s[0]  # noqa: E731
                       + math.cos(p.yaw_rad) * p.velocity_ned_m_s[1])(w.pose())
    t63, over, settle, final = metrics(step_response(w, (0.0, 0.3, 0.0, 0.0), right, 3.0), 0.3)
    assert 0.34 <= t63 <= 0.52 and over < 0.03 and final == pytest.approx(1.0, abs=0.02)
    w.command_velocity(0, 0, 0, 0)
    w.run_for(2.0)
    up = lambda w: -w.pose().velocity_ned_m_s[2]  # noqa: E731
    t63, over, settle, final = metrics(step_response(w, (0.0, 0.0, -0.3, 0.0), up, 2.5), 0.3)
    tau_z = FREE.vehicle.vertical_time_constant_s
    print(f"climb 0.3 m/s step: t63 {t63:.3f} s (tau {tau_z} s), overshoot {over * 100:.2f} %")
    assert tau_z * 0.85 <= t63 <= tau_z * 1.4 and over < 0.05 and final == pytest.approx(1.0, abs=0.02)


def test_yaw_rate_step_response():
    w = hovering()
    rate = lambda w: w.pose().rates_body_rad_s[2]  # noqa: E731
    t63, over, settle, final = metrics(step_response(w, (0.0, 0.0, 0.0, 0.5), rate, 2.0), 0.5)
    print(f"yaw rate 0.5 rad/s step: t63 {t63:.3f} s, overshoot {over * 100:.2f} %, final {final:.4f}")
    assert 0.08 <= t63 <= 0.25
    assert over < 0.05 and final == pytest.approx(1.0, abs=0.01)
    # NED: a positive yaw rate turns clockwise seen from above (yaw increases)
    assert w.pose().yaw_rad > 0.6


def test_speed_and_tilt_limits():
    w = hovering()
    v = FREE.vehicle
    w.command_velocity(3.0, 0, 0, 0, timeout_s=1e9)  # clipped to max_speed_m_s
    speeds, tilts = [], []
    for _ in range(int(4.0 / w.control_dt)):
        w.step()
        p = w.pose()
        speeds.append(math.hypot(*p.velocity_ned_m_s[:2]))
        tilts.append(math.acos(max(-1.0, min(1.0, p.R[2, 2]))))
    assert np.mean(speeds[-100:]) == pytest.approx(v.max_speed_m_s, abs=0.02)
    assert max(speeds) < v.max_speed_m_s * 1.03
    assert math.degrees(max(tilts)) <= math.degrees(v.max_tilt_rad) + 0.5
    # a vehicle limited to 12 deg saturates on a 2 m/s velocity reversal
    sc = dataclasses.replace(FREE, vehicle=dataclasses.replace(FREE.vehicle, max_tilt_rad=math.radians(12)))
    w = hovering(sc)
    w.command_velocity(-1.0, 0, 0, 0, timeout_s=1e9)
    w.run_for(3.0)
    w.command_velocity(1.0, 0, 0, 0, timeout_s=1e9)
    tilts = []
    for _ in range(int(3.0 / w.control_dt)):
        w.step()
        tilts.append(math.acos(max(-1.0, min(1.0, w.pose().R[2, 2]))))
    assert math.degrees(max(tilts)) == pytest.approx(12.0, abs=0.8)


def test_gusts_push_the_vehicle_and_are_seeded():
    gusty = dataclasses.replace(FREE, wind=WindConfig(gust_std_m_s=0.3, gust_time_constant_s=1.0))
    calm_w, w1, w2 = hovering(), hovering(gusty), hovering(gusty)
    for w in (calm_w, w1, w2):
        w.command_velocity(0, 0, 0, 0, timeout_s=1e9)
        w.run_for(8.0)
    v_calm = np.hypot(*calm_w.pose().velocity_ned_m_s[:2])
    speeds = []
    for _ in range(200):
        w1.step()
        speeds.append(np.hypot(*w1.pose().velocity_ned_m_s[:2]))
    w2.run_for(200 * w2.control_dt)
    assert max(speeds) > 0.01 > v_calm
    assert w1.pose().position_ned_m == w2.pose().position_ned_m


def test_odometry_drift_is_bounded_and_nonzero():
    sc = dataclasses.replace(FREE, odometry=OdometryConfig())
    errs, yaw_errs = [], []
    for seed in range(3):
        w = hovering(dataclasses.replace(sc, seed=seed))
        w.command_velocity(0.3, 0, 0, 0.1, timeout_s=1e9)
        w.run_for(20.0)
        p = w.pose()
        # odometry frame: origin at the spawn point, x along the initial heading (0 here)
        true = np.array(p.position_ned_m) - np.array([0.0, 0.0, -0.025])
        errs.append(float(np.linalg.norm(np.array(w.odometry.position) - true)))
        yaw_errs.append(abs(wrap(w.odometry.yaw - p.yaw_rad)))
    print("odometry position error after ~22 s:", np.round(errs, 3), "m; yaw error (deg):",
          np.round(np.degrees(yaw_errs), 3))
    assert min(errs) > 0.005
    assert max(errs) < 0.6
    assert 0.0 < max(yaw_errs) < math.radians(3.0)
    # perfect odometry: the estimate is the truth (up to the spawn offset)
    w = hovering()
    w.command_velocity(0.3, 0.1, 0, 0.1, timeout_s=1e9)
    w.run_for(10.0)
    true = np.array(w.pose().position_ned_m) - np.array([0.0, 0.0, -0.025])
    assert np.allclose(w.odometry.position, true, atol=2e-3)


def test_move_relative_lands_where_odometry_says():
    sc = dataclasses.replace(FREE, odometry=OdometryConfig(scale_error_std=0.05, velocity_bias_std_m_s=0.01))
    w = hovering(sc)
    o0, p0 = np.array(w.odometry.position), np.array(w.pose().position_ned_m)
    w.move(1.2, 0.4, -0.2, 0.3)
    assert w.run_until(lambda: w.autopilot.done, 30.0)
    o1, p1 = np.array(w.odometry.position), np.array(w.pose().position_ned_m)
    cmd = np.array([1.2, 0.4, -0.2])  # initial heading 0: level frame = odometry frame = world axes
    odo_err = np.linalg.norm((o1 - o0) - cmd)
    true_err = np.linalg.norm((p1 - p0) - cmd)
    print(f"move_relative: odometry error {odo_err * 100:.1f} cm, true error {true_err * 100:.1f} cm")
    assert odo_err < 0.035  # Autopilot.MOVE_TOL_M = 3 cm
    assert 0.01 < true_err < 0.2
    # and with perfect odometry, the truth is on target
    w = hovering()
    p0 = np.array(w.pose().position_ned_m)
    w.move(-0.8, 0.6, 0.3, 0.5)
    assert w.run_until(lambda: w.autopilot.done, 30.0)
    assert np.linalg.norm(np.array(w.pose().position_ned_m) - p0 - [-0.8, 0.6, 0.3]) < 0.035


def test_turn_by_odometry():
    w = hovering()
    y0 = w.pose().yaw_rad
    w.turn(math.pi, math.radians(45))
    t0 = w.time_s
    assert w.run_until(lambda: w.autopilot.done, 20.0)
    assert w.time_s - t0 == pytest.approx(4.0 + 0.6, abs=1.0)  # 180 deg at 45 deg/s plus the approach
    assert abs(wrap(w.pose().yaw_rad - y0 - math.pi)) < math.radians(1.5)
    # turns longer than half a turn go the long way round, as commanded (here 270 deg counter-clockwise)
    y0 = w.pose().yaw_rad
    w.turn(-1.5 * math.pi, math.radians(90))
    rates = []
    while not w.autopilot.done and w.time_s < 30:
        w.step()
        rates.append(w.pose().rates_body_rad_s[2])
    assert max(rates) < math.radians(5) and min(rates) < math.radians(-80)
    assert abs(wrap(w.pose().yaw_rad - y0 + 1.5 * math.pi)) < math.radians(1.5)


def test_land_and_emergency_stop():
    w = hovering()
    w.land()
    assert w.run_until(lambda: w.autopilot.done, 20.0)
    assert w.autopilot.mode is Mode.OFF and not w.autopilot.motors_on
    assert w.pose().position_ned_m[2] == pytest.approx(-0.025, abs=0.003)
    w = hovering()
    w.estop()
    w.run_for(1.5)
    assert w.pose().position_ned_m[2] == pytest.approx(-0.025, abs=0.01)  # fell 1.5 m to the floor
    assert w.autopilot.mode is Mode.ESTOP and w.truth.collisions == []


def test_a_landing_pushes_through_the_ground_effect_whatever_integral_the_flight_left():
    """A vertical integral left by the flight that holds 0.25 m/s^2 of thrust up (an odometry's vertical
    bias leaves such), a slow vehicle (92 g, vertical loop 0.49 s; rig-24-10's): the descent's error stays
    above the band the integral runs in, and the vehicle hovered 4-8 cm above the floor until the landing
    timed out.  The landing's integral runs while the vehicle stays put: down in 12 s."""
    rig = dataclasses.replace(FREE.vehicle, mass_kg=0.092, velocity_time_constant_s=0.567,
                              vertical_time_constant_s=0.487)
    w = hovering(dataclasses.replace(FREE, vehicle=rig))
    w.inner.i_d = -0.1
    w.land()
    assert w.run_until(lambda: w.autopilot.done, 20.0)
    assert w.autopilot.mode is Mode.OFF and w.time_s < 1.5 + 12.0
    assert w.pose().position_ned_m[2] == pytest.approx(-0.03, abs=0.006)


def test_physics_is_deterministic_under_a_seed():
    sc = dataclasses.replace(FREE, odometry=OdometryConfig(), wind=WindConfig(gust_std_m_s=0.1))

    def run(s):
        w = World(s, render=False)
        w.takeoff()
        w.run_until(lambda: w.autopilot.done, 10.0)
        w.command_velocity(0.4, -0.1, 0.0, 0.2, timeout_s=1e9)
        w.run_for(3.0)
        w.move(0.5, 0.2, 0.0, 0.3)
        w.run_until(lambda: w.autopilot.done, 20.0)
        return np.array(w.data.qpos).copy(), list(w.odometry.position), w.time_s, list(w.trace)

    a, b = run(sc), run(sc)
    assert np.array_equal(a[0], b[0]) and a[1] == b[1] and a[2] == b[2] and a[3] == b[3]
    c = run(dataclasses.replace(sc, seed=sc.seed + 1))
    assert not np.array_equal(a[0], c[0])


def test_odometry_yaw_scale_error_makes_a_half_turn_on_odometry_short_or_long():
    import numpy as np

    from sitl.dynamics import Odometry, wrap
    from sitl.scenarios import OdometryConfig

    cfg = OdometryConfig(scale_error_std=0.0, velocity_bias_std_m_s=0.0, velocity_bias_walk_m_s_per_sqrt_s=0.0,
                         yaw_drift_rate_std_rad_s=0.0, yaw_walk_rad_per_sqrt_s=0.0, yaw_scale_error=0.02)
    o = Odometry(cfg, np.random.default_rng(0))
    o.reset(0.3)
    yaw = 0.3
    while abs(o.yaw) < math.pi - 0.002:  # turn until the odometry says half a turn
        yaw = wrap(yaw + 0.001)
        o.update((0.0, 0.0, 0.0), yaw, 0.004)
    turned = wrap(yaw - 0.3) % (2 * math.pi)
    assert turned == pytest.approx(math.pi / 1.02, abs=0.003)


def test_a_sluggish_vehicle_moves_and_turns_by_odometry_within_the_backends_time_limit():
    """The autopilot's position and yaw loops are scaled to the airframe's response: a vehicle whose velocity
    answers in 0.9 s (0.6 s vertically; the default 0.4 / 0.3 s) moves 1.1 m at 0.5 m/s with little
    overshoot and settles within the time ``SimVehicle`` allows a move (3 x distance / speed + 10 s); with the
    default airframe's gains it overshot by 16 cm.  The default airframe keeps its gains."""
    slow = dataclasses.replace(FREE, vehicle=dataclasses.replace(FREE.vehicle, velocity_time_constant_s=0.9,
                                                                 vertical_time_constant_s=0.6,
                                                                 yaw_rate_time_constant_s=0.3))
    w = hovering(slow, settle_s=3.0)
    p0 = np.array(w.pose().position_ned_m)
    t0 = w.time_s
    w.move(1.1, 0.0, 0.0, 0.5)
    furthest = 0.0
    while not w.autopilot.done and w.time_s - t0 < 3.0 * 1.1 / 0.5 + 10.0:
        w.step()
        furthest = max(furthest, float(w.pose().position_ned_m[0] - p0[0]))
    assert w.autopilot.done
    assert furthest - 1.1 < 0.05
    assert np.linalg.norm(np.array(w.pose().position_ned_m) - p0 - [1.1, 0.0, 0.0]) < 0.08
    y0, t0 = w.pose().yaw_rad, w.time_s
    w.turn(math.pi, math.radians(90))
    assert w.run_until(lambda: w.autopilot.done, 3.0 * math.pi / math.radians(90) + 10.0)
    assert abs(wrap(w.pose().yaw_rad - y0 - math.pi)) < math.radians(1.5)
    assert w.autopilot.kp_move == pytest.approx(1.5 * 0.4 / 0.9)
    assert (World(FREE, render=False).autopilot.kp_move, World(FREE, render=False).autopilot.kp_yaw) == (1.5, 2.5)
