"""Proximity aerodynamics: the formulas' documented magnitudes, and their switches in the world."""

from __future__ import annotations

import dataclasses
import math

import pytest

from sitl import aero
from sitl.scenarios import AeroConfig, OdometryConfig, WindConfig, builtin
from sitl.world import World

R = 0.038  # prop radius (m)

BASE = dataclasses.replace(builtin("paper-1")[0], odometry=OdometryConfig(enabled=False),
                           wind=WindConfig(gust_std_m_s=0.0))
OFF = AeroConfig(ground_effect=False, ceiling_effect=False, wall_effect=False, box_turbulence=False)


def test_ground_effect_cheeseman_bennett_magnitudes():
    assert aero.ground_effect_ratio(0.05, R) == pytest.approx(1.038, abs=0.001)   # +3.8 % at 5 cm
    assert aero.ground_effect_ratio(0.02, R) == pytest.approx(1.29, abs=0.01)
    assert aero.ground_effect_ratio(0.10, R) == pytest.approx(1.009, abs=0.001)
    assert 1.0 < aero.ground_effect_ratio(0.20, R) < 1.003
    assert aero.ground_effect_ratio(math.inf, R) == 1.0
    # clamped below R/2 instead of the pole at R/4
    assert aero.ground_effect_ratio(0.001, R) == pytest.approx(aero.ground_effect_ratio(R / 2, R)) == \
        pytest.approx(4 / 3)


def test_ceiling_effect_magnitudes():
    assert aero.ceiling_effect_ratio(0.05, R) == pytest.approx(1.018, abs=0.001)
    assert aero.ceiling_effect_ratio(0.02, R) == pytest.approx(1.10, abs=0.005)
    assert aero.ceiling_effect_ratio(0.10, R) == pytest.approx(1.0045, abs=0.0005)
    assert aero.ceiling_effect_ratio(0.001, R) == aero.CEILING_RATIO_MAX == 1.37
    assert aero.ceiling_effect_ratio(math.inf, R) == 1.0


def test_wall_force_and_vertex_magnitudes():
    assert aero.wall_force_ratio(1.5 * R, R) == pytest.approx(0.02)
    assert aero.wall_force_ratio(2.0 * R, R) == pytest.approx(0.0068, abs=0.0002)
    assert aero.wall_force_ratio(3.0 * R, R) == 0.0
    assert aero.wall_force_ratio(0.043, R) == pytest.approx(0.050, abs=0.001)  # guards touching the wall
    assert aero.vertex_thrust_ratio(1.5 * R, 1.5 * R, 2.5 * R, R) == pytest.approx(0.93)
    assert aero.vertex_thrust_ratio(1.5 * R, 3.0 * R, 2.5 * R, R) == pytest.approx(1.0)
    assert aero.vertex_thrust_ratio(1.5 * R, 1.5 * R, 5.0 * R, R) == pytest.approx(1.0)


def _effects(scenario, pos, yaw=0.0):
    """Aero state after one control step at a teleported pose, motors on."""
    w = World(scenario, render=False)
    w.takeoff()
    w.set_pose(pos, yaw)
    w.step()
    return w, w.aero_state


@pytest.mark.parametrize("on", [True, False])
def test_ground_effect_in_the_world(on):
    sc = dataclasses.replace(BASE, aero=AeroConfig() if on else OFF)
    ph = sc.vehicle.prop_height_m
    w, a = _effects(sc, (0.0, 0.0, -(0.05 - ph)))  # prop discs 5 cm above the floor
    assert a.prop_height_m == pytest.approx(0.05, abs=1e-4)
    assert a.ground_ratio == (pytest.approx(1.0375, abs=0.0005) if on else 1.0)
    assert a.thrust_ratio == pytest.approx(a.ground_ratio * a.ceiling_ratio * a.vertex_ratio)
    # the applied vertical force is the thrust times the ratio (minus drag, zero at rest)
    fz = w.data.xfrc_applied[w.body_id, 2]
    assert fz == pytest.approx(-w.inner.thrust * a.thrust_ratio, rel=1e-6)


def test_ground_effect_reduces_the_hover_thrust_command():
    thrust = {}
    for on in (True, False):
        sc = dataclasses.replace(BASE, aero=AeroConfig(ground_effect=on, wall_effect=False))
        w = World(sc, render=False)
        w.takeoff(0.3)
        w.run_until(lambda: w.autopilot.done, 10.0)
        w.run_for(2.0)
        w.move(0.0, 0.0, w.range_down_m - 0.045, 0.2)  # down to 4.5 cm centre height (6 cm prop height)
        w.run_until(lambda: w.autopilot.done, 20.0)
        w.run_for(6.0)
        thrust[on] = w.inner.thrust
        assert w.aero_state.prop_height_m == pytest.approx(0.06, abs=0.01)
    weight = BASE.vehicle.mass_kg * 9.81
    assert thrust[False] == pytest.approx(weight, rel=0.003)
    assert thrust[True] == pytest.approx(weight / aero.ground_effect_ratio(0.06, R), rel=0.005)


@pytest.mark.parametrize("on", [True, False])
def test_ceiling_effect_under_the_box_lid(on):
    sc = dataclasses.replace(BASE, aero=dataclasses.replace(OFF, ceiling_effect=on))
    ph = sc.vehicle.prop_height_m
    lid = -1.0 - 0.375 + 0.01  # inner face of the lid (entrance centre 1 m up, box 0.75 high)
    w, a = _effects(sc, (4.1, 0.0, lid + 0.05 + ph))
    assert a.ceiling_distance_m == pytest.approx(0.05, abs=1e-4)
    assert a.ceiling_ratio == (pytest.approx(1.0177, abs=0.0005) if on else 1.0)
    assert w.truth.inside_box


@pytest.mark.parametrize("on", [True, False])
def test_sidewall_suction_inside_the_box(on):
    sc = dataclasses.replace(BASE, aero=dataclasses.replace(OFF, wall_effect=on))
    v = sc.vehicle
    wall = 0.375 - 0.01  # inner face of the right wall, y
    y = wall - 1.5 * v.prop_radius_m - v.rotor_offset_m  # nearest rotor centres 1.5 R from the wall
    w, a = _effects(sc, (4.1, y, -1.0))
    fx, fy, _ = a.wall_force_ned_n
    if on:
        assert fy == pytest.approx(0.02, abs=0.0005) and abs(fx) < 1e-6  # 2 % of thrust toward the wall
        assert w.data.xfrc_applied[w.body_id, 1] == pytest.approx(0.02 * w.inner.thrust * a.thrust_ratio, rel=1e-3)
    else:
        assert fy == 0.0 and a.vertex_ratio == 1.0


def test_vertex_effect_in_the_inner_corner():
    sc = dataclasses.replace(BASE, aero=dataclasses.replace(OFF, wall_effect=True))
    v = sc.vehicle
    off = 1.5 * v.prop_radius_m + v.rotor_offset_m
    x = 3.5 + 1.2 - 0.01 - off          # 1.5 R from the back wall
    y = 0.375 - 0.01 - off              # 1.5 R from the right wall
    z = (-1.0 + 0.375 - 0.01) - 2.5 * v.prop_radius_m + v.prop_height_m  # props 2.5 R above the inner floor
    _, a = _effects(sc, (x, y, z))
    assert a.vertex_ratio == pytest.approx(0.93, abs=1e-3)
    assert a.thrust_ratio == pytest.approx(0.93, abs=1e-3)


def test_box_turbulence_only_inside_and_switchable():
    def wander(aero_cfg, start):
        sc = dataclasses.replace(BASE, aero=aero_cfg)
        w = World(sc, render=False)
        w.takeoff()
        w.set_pose(start, 0.0)
        w.hold()
        xs = []
        for _ in range(int(4.0 / w.control_dt)):
            w.step()
            xs.append(w.pose().position_ned_m)
        return max(abs(p[1] - start[1]) for p in xs[250:])

    inside = (4.1, 0.0, -1.0)
    assert wander(AeroConfig(), inside) > 2 * wander(OFF, inside) + 0.002
    outside = (2.0, 0.0, -1.0)
    assert wander(dataclasses.replace(OFF, box_turbulence=True), outside) < 0.003
