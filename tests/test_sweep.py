"""Sweeps: the hard scenario family, the sweep report and the runners (process pool, Ray)."""

import asyncio
import json
import math
from dataclasses import replace

import pytest

from companion.commands.sweep import conditions, fly_on_ray, summarise, write_report
from companion.errors import ConfigError
from sitl.scenarios import (DARK_ROOM_ALBEDO, HARD_RANGES, RIG_RANGES, LightingConfig, dumps, entrance_in_view, loads,
                            resolve)


def test_hard_family_spans_its_ranges_reproducibly():
    a = resolve("hard", trials=60, seed=11)
    assert [s.name for s in a[:2]] == ["hard-11-0", "hard-11-1"]
    assert dumps(a[5]) == dumps(resolve("hard", trials=60, seed=11)[5])   # same seed, same worlds
    assert loads(dumps(a[5])) == a[5]                                       # a TOML file reproduces one
    fps = [s.camera.fps for s in a]
    lat = [s.camera.latency_s for s in a]
    assert 5.0 <= min(fps) < 8.0 and 27.0 < max(fps) <= 30.0
    assert 0.05 <= min(lat) < 0.08 and 0.22 < max(lat) <= 0.25
    assert max(abs(s.box.yaw_rad) for s in a) <= HARD_RANGES["box_abs_yaw_rad"] + 1e-9
    assert max(abs(s.box.yaw_rad) for s in a) > math.radians(15)
    assert all(0.6 <= s.box.entrance_height_m <= 1.6 for s in a)
    assert max(abs(s.odometry.yaw_scale_error) for s in a) > 0.015
    assert all(s.wind.gust_std_m_s >= 0.1 for s in a)
    c = [conditions(s) for s in a]
    assert all(1.79 <= x["start_distance_m"] <= 3.51 for x in c)
    assert max(x["start_side_m"] for x in c) > 1.5
    # Some starts have the entrance at the edge of the view or out of it: the search has work to do.
    assert 0 < sum(not entrance_in_view(s) for s in a) < len(a) / 2


def test_dark_family_is_the_hard_family_in_a_dark_room():
    hard, dark = resolve("hard", trials=20, seed=11), resolve("dark", trials=20, seed=11)
    assert [s.name for s in dark[:2]] == ["dark-11-0", "dark-11-1"]
    for h, d in zip(hard, dark):
        lo, hi = DARK_ROOM_ALBEDO
        assert lo * h.lighting.box_interior - 1e-3 <= d.lighting.room_albedo <= hi * h.lighting.box_interior + 1e-3
        # draw for draw the same world, only the room darkened
        assert replace(d, name=h.name, lighting=replace(d.lighting, room_albedo=1.0)) == h
    assert h.lighting.room_albedo == 1.0 and conditions(d)["room"] == d.lighting.room_albedo
    assert loads(dumps(dark[3])) == dark[3]
    with pytest.raises(ConfigError, match="room_albedo"):
        LightingConfig(room_albedo=1.5)


def test_rig_family_is_the_hard_family_on_another_rig():
    """Draw for draw the hard world, with another camera (intrinsics, distortion, tilt, offset), airframe
    dynamics and entrance (the box grown with a wider one); every draw makes a valid mission config."""
    from companion.config import MissionConfig

    hard, rig = resolve("hard", trials=40, seed=11), resolve("rig", trials=40, seed=11)
    assert [s.name for s in rig[:2]] == ["rig-11-0", "rig-11-1"]
    r = RIG_RANGES
    for h, g in zip(hard, rig):
        assert replace(g, name=h.name, camera=h.camera, vehicle=h.vehicle, window=h.window, box=h.box) == h
        assert replace(g.camera, model=h.camera.model, tilt_rad=0.0, offset_m=(0.0, 0.0, 0.0)) == h.camera
        f = g.camera.model.fx / h.camera.model.fx
        assert r["focal_scale"][0] - 1e-3 <= f <= r["focal_scale"][1] + 1e-3
        assert abs(g.camera.model.cx - h.camera.model.cx) <= r["abs_principal_offset_px"] + 0.01
        assert r["tilt_rad"][0] - 1e-4 <= g.camera.tilt_rad <= r["tilt_rad"][1] + 1e-4
        tau = r["velocity_time_constant_s"]
        assert tau[0] <= g.vehicle.velocity_time_constant_s <= tau[1]
        w = g.window
        assert r["entrance_width_m"][0] <= w.width_m <= r["entrance_width_m"][1]
        assert r["entrance_aspect"][0] - 0.01 <= w.width_m / w.height_m <= r["entrance_aspect"][1] + 0.01
        k = g.box.width_m / h.box.width_m
        assert k == pytest.approx(max(1.0, w.width_m / h.window.width_m), abs=2e-3)
        assert g.box.entrance_height_m >= g.box.height_m / 2
        MissionConfig(camera=g.camera.model, window=w, box=g.box.shape)  # the mission flies it
    fx = [g.camera.model.fx for g in rig]
    assert min(fx) < 0.9 * 466.0 and max(fx) > 1.15 * 466.0
    assert min(g.window.width_m for g in rig) < 0.46 and max(g.window.width_m for g in rig) > 0.56
    assert loads(dumps(rig[3])) == rig[3]
    assert conditions(rig[3])["fx_px"] == rig[3].camera.model.fx


def _flight(name, ok, phase="LAND", reason="passed", fps=30.0, exit_by="exit"):
    return {"scenario": name, "success": ok, "phase": phase, "reason": reason, "exit_by": exit_by,
            "passed_through": ok, "collisions": 0, "duration_s": 20.0, "min_clearance_m": 0.05,
            "phase_durations_s": {"ALIGN": 5.0 if ok else 60.0, "ENTER": 6.0},
            "conditions": {"fps": fps, "latency_ms": 120.0, "gust_m_s": 0.1, "light": 1.0, "interior": 0.5,
                           "start_distance_m": 2.2, "start_side_m": 0.3}}


def test_report_gives_success_by_condition_reasons_and_phase_times(tmp_path):
    flights = [_flight(f"f{i}", True, fps=6.0 if i < 4 else 25.0) for i in range(8)]
    flights += [_flight("bad1", False, "ALIGN", "ALIGN took longer than its timeout", fps=6.0),
                _flight("bad2", False, "ALIGN_EXIT", "exit not seen; unsafe: landing inside", fps=25.0)]
    s = summarise(flights)
    assert s["success_by_condition"]["fps"]["0-8"] == {"flights": 5, "success_rate": 0.8}
    assert s["success_by_condition"]["fps"]["20-31"] == {"flights": 5, "success_rate": 0.8}
    assert s["failure_reasons"] == {"ALIGN: ALIGN took longer than its timeout": 1,
                                    "ALIGN_EXIT: exit not seen; unsafe: landing inside": 1}
    assert s["phase_time_s"]["ALIGN"]["median"] == 5.0 and s["phase_time_s"]["ALIGN"]["max"] == 60.0
    assert s["ended_inside"] == ["bad2"]
    report = {"trials": 10, "success_rate": 0.8, "collisions": 0, "median_duration_s": 20.0, "flights": flights}
    write_report(report, tmp_path)
    data = json.loads((tmp_path / "report.json").read_text())
    assert data["trials"] == 10 and "flights" not in data and data["exits"] == {"exit": 10}
    assert (tmp_path / "report.png").stat().st_size > 10_000


def _square(job):
    return {"job": job, "value": job * job}


@pytest.mark.slow
def test_ray_runner_keeps_the_job_order():
    pytest.importorskip("ray")
    flights, seen = [], []
    asyncio.run(fly_on_ray(_square, list(range(5)), "", flights, seen.append))
    assert [f["value"] for f in flights] == [0, 1, 4, 9, 16] and seen == list(range(5))
