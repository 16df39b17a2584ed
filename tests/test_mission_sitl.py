"""Closed-loop flights: the mission on the embedded SITL vehicle, the main path and the failsafes.

Every flight here is real: MuJoCo physics, the rendered camera with its latency, the vision, the
controller and the mission loop, stepped in simulated time.
"""

import asyncio
import dataclasses
import json
import math

import pytest

from companion.commands.sim import fly_scenario
from companion.config import MissionConfig
from companion.flightlog import read_log
from companion.mission import fly
from sitl.scenarios import resolve
from vehicles.base import VehicleError, VehicleTimeout
from vehicles.sim import SimVehicle

pytestmark = pytest.mark.slow


def mission_config(scenario) -> MissionConfig:
    return dataclasses.replace(MissionConfig(), camera=scenario.camera.model, window=scenario.window,
                               box=scenario.box.shape, airframe=scenario.vehicle.airframe)


def test_paper_1_flies_in_and_out_without_touching(tmp_path):
    scenario = resolve("paper-1")[0]
    summary = asyncio.run(fly_scenario(scenario, tmp_path / "f", MissionConfig(), video=True))
    assert summary["success"], summary["reason"]
    assert summary["collisions"] == 0 and summary["passed_through"]
    assert summary["phase"] == "LAND"
    assert summary["min_clearance_m"] > 0.02
    assert summary["reference_captured"]  # Part 2 reference taken in flight
    assert 10.0 < summary["duration_s"] < 60.0
    phases = list(summary["phase_durations_s"])
    assert phases == ["TAKEOFF", "SEARCH", "ALIGN", "ENTER", "TURN", "ALIGN_EXIT", "EXIT", "LAND"]
    out = tmp_path / "f"
    for name in ("log.jsonl", "plots.png", "video.mp4"):
        assert (out / name).stat().st_size > 10_000, name
    rows = read_log(out / "log.jsonl")
    assert rows == sorted(rows, key=lambda r: r["t_s"])
    aligned = [r for r in rows if r["phase"] == "ALIGN" and r["aligned"]]
    assert aligned and abs(aligned[-1]["y_error_m"]) < 0.015 and abs(aligned[-1]["z_error_m"]) < 0.015
    assert 1.55 < aligned[-1]["depth_m"] < 1.65
    exit_rows = [r for r in rows if r["phase"] == "ALIGN_EXIT" and r.get("obs")]
    assert exit_rows and 0.7 < exit_rows[-1]["depth_m"] < 0.95
    # the moves into the box and out of it are flown by the mission, a velocity command on every frame
    for phase in ("ENTER", "EXIT"):
        blind = [r for r in rows if r["phase"] == phase and r.get("vision") == "none"]
        assert len(blind) > 40 and all("cmd" in r for r in blind)
        assert [r["frame_seq"] for r in blind] == sorted({r["frame_seq"] for r in blind})
        steps = [b["t_s"] - a["t_s"] for a, b in zip(blind, blind[1:])]
        assert max(steps) < 0.1 and sorted(steps)[len(steps) // 2] == pytest.approx(1 / 30, abs=0.01)
    assert abs(summary["entry_offset_m"][0]) < 0.03 and abs(summary["exit_offset_m"][0]) < 0.03
    assert json.loads((out / "summary.json").read_text())["success"] is True


def test_a_slow_camera_400_ms_late_still_flies_in_and_out(tmp_path):
    """10 fps, 400 ms of latency (+80 ms of jitter), 10 % of the frames dropped: beyond the hard family's
    250 ms, about a Tello's video through a laptop.  Servoed on errors a latency old, the vehicle swung
    +-10 cm in ALIGN_EXIT until the phase timed out (3 of 4 such flights, 5 collisions); carried to the pose
    of now by the odometry, it aligns and leaves by the exit."""
    base = resolve("laggy-video")[0]  # its 250 ms and 20 fps made worse
    scenario = base.replace(camera=dataclasses.replace(base.camera, fps=10.0, latency_s=0.4, latency_jitter_s=0.08,
                                                       drop_prob=0.1))
    summary = asyncio.run(fly_scenario(scenario, tmp_path / "f", MissionConfig(), video=False))
    assert summary["success"], summary["reason"]  # before: it retraced after the time-out and hit the box
    assert summary["collisions"] == 0 and summary["exit_by"] == "exit"
    assert 350.0 < summary["frame_latency_ms"] < 550.0


def test_the_exit_is_predicted_at_the_height_the_box_floor_gives(tmp_path):
    """paper-1 with an odometry whose height drifts (its vertical bias drawn with a std of 2.5 cm/s): 6.6 cm
    off as the vehicle enters, more by the half turn.  Predicted from the odometry alone, the exit was never
    found (no answer for 5 s, then a retrace into the box's wall, 2 contacts).  Inside the box the range
    sensor reads the box's floor, a known height below the opening: predicted at that height, the exit is
    a median of 14-16 px from the answer over the first four frames (16 px since the half turn holds that
    height too, and ALIGN_EXIT takes 0.8 s instead of 4.4; the first frame, exposed as the turn ended,
    35 px before), and the flight leaves by the exit."""
    base = resolve("paper-1")[0]
    scenario = base.replace(odometry=dataclasses.replace(base.odometry, vertical_bias_std_m_s=0.025))
    summary = asyncio.run(fly_scenario(scenario, tmp_path / "f", MissionConfig(), video=False, mcap=False))
    assert summary["success"], summary["reason"]
    assert summary["exit_by"] == "exit" and summary["collisions"] == 0
    rows = [r for r in read_log(tmp_path / "f" / "log.jsonl") if r["phase"] == "ALIGN_EXIT" and r.get("obs")]
    offsets = sorted(r["obs"]["prior_offset_px"] for r in rows[:4])
    assert (offsets[1] + offsets[2]) / 2 < 20.0 and offsets[-1] < 40.0


class FailingOnTheWayIn(SimVehicle):
    """The real SITL vehicle whose autopilot refuses velocity setpoints once it is 0.6 m from the entrance
    (offboard lost as ENTER's move into the box begins)."""

    async def send_velocity(self, command):
        if self.true_pose().position_ned_m[0] > 3.5 - 0.6:
            raise VehicleError("velocity setpoint refused (injected)")
        await super().send_velocity(command)


class StuckLanding(SimVehicle):
    """The real SITL vehicle that cannot touch down (as one pinned against the box's wall by its
    position hold): the landing holds where it is and times out."""

    async def land(self):
        await self.hold()
        raise VehicleTimeout("land did not finish (injected)")


def test_a_landing_that_never_finishes_keeps_the_flights_summary(tmp_path, monkeypatch):
    """The flight fails (its mission time-out), its landing and the landing on the way out of the vehicle's
    context fail too: the sweep still gets the flight's own summary, scored, with what happened after it
    (before, the second landing's error replaced it by a "crashed" line without a reason of the flight's)."""
    import vehicles.sim

    monkeypatch.setattr(vehicles.sim, "SimVehicle", StuckLanding)
    scenario = resolve("paper-1")[0]
    config = dataclasses.replace(MissionConfig(), timeouts=dataclasses.replace(MissionConfig().timeouts,
                                                                               mission_s=6.0))
    summary = asyncio.run(fly_scenario(scenario, tmp_path / "f", config, video=False, mcap=False))
    assert not summary["success"] and summary["ended"] == "failed"
    assert "timeouts.mission_s" in summary["reason"] and summary["phase"] in ("SEARCH", "ALIGN")
    assert summary["landed"] is False and summary["final_height_m"] > 0.5 and summary["collisions"] == 0
    assert summary["after_flight"] == "VehicleTimeout: land did not finish (injected)"
    assert json.loads((tmp_path / "f" / "summary.json").read_text())["after_flight"] == summary["after_flight"]


def test_a_pitching_quad_at_5_fps_aligns_on_the_attitude_each_frame_was_exposed_at(tmp_path):
    """Rig seed 41's flight 7: 5.4 fps, a 81 g quad that pitches 3-4 degrees within a frame of a forward
    command.  Levelled with the attitude interpolated between the controller's ticks (185 ms apart), Z_e
    jumped +-6 cm from frame to frame while the vehicle held its height; "lined up" and the walking pace
    into the band (0.2 m/s) came and went each frame, and ALIGN timed out after 60 s.  With the
    simulator's 100 Hz telemetry rows it aligns and flies in and out."""
    from sitl.scenarios.hard import rig_scenarios

    scenario = rig_scenarios(8, seed=41)[7]
    assert scenario.camera.fps < 6.0
    summary = asyncio.run(fly_scenario(scenario, tmp_path / "f", MissionConfig(), video=False))
    assert summary["success"], summary["reason"]  # before: "ALIGN took longer than its timeout"
    assert summary["collisions"] == 0 and summary["exit_by"] == "exit"
    assert summary["phase_durations_s"]["ALIGN"] < 40.0


class NoHistory(SimVehicle):
    """The real SITL vehicle whose telemetry history fails (a backend written outside this repository)."""

    def telemetry_history(self, since_s):
        raise RuntimeError("no history here (injected)")


def test_a_vehicle_whose_telemetry_history_fails_is_flown_without_it(caplog):
    scenario = resolve("paper-1")[0]

    async def go():
        async with NoHistory(scenario) as vehicle:
            return await fly(vehicle, mission_config(scenario))

    with caplog.at_level("WARNING", logger="companion.mission"):
        result = asyncio.run(go())
    assert result.success, result.reason
    said = [r for r in caplog.records if "telemetry history failed" in r.getMessage()]
    assert len(said) == 1 and "no history here" in said[0].getMessage()


def test_vehicle_error_mid_flight_ends_in_a_landing():
    scenario = resolve("paper-1")[0]

    async def go():
        async with FailingOnTheWayIn(scenario) as vehicle:
            result = await fly(vehicle, mission_config(scenario))
            return result, vehicle.flying, vehicle.true_pose(), vehicle.truth

    result, flying, pose, truth = asyncio.run(go())
    assert not result.success and "refused (injected)" in result.reason
    assert result.phase == "ENTER" and result.to_json()["ended"] == "error"
    assert not flying and pose.position_ned_m[2] > -0.05  # on the floor, in front of the box
    assert pose.position_ned_m[0] < 3.4 and not truth.collided


def test_cancellation_lands_and_reraises():
    scenario = resolve("paper-2")[0]

    async def go():
        async with SimVehicle(scenario) as vehicle:
            ticks = []
            task = asyncio.ensure_future(fly(vehicle, mission_config(scenario), on_tick=ticks.append))
            while len(ticks) < 60:  # well into the approach, moving
                await asyncio.sleep(0)
            speed_before = math.hypot(*vehicle.true_pose().velocity_ned_m_s[:2])
            task.cancel()
            with pytest.raises(asyncio.CancelledError):
                await task
            return speed_before, vehicle.flying, vehicle.true_pose()

    speed_before, flying, pose = asyncio.run(go())
    assert speed_before > 0.05
    assert not flying
    assert pose.position_ned_m[2] > -0.05
    assert math.hypot(*pose.velocity_ned_m_s) < 0.05


def test_frames_too_old_count_as_lost_and_the_failsafe_lands():
    base = resolve("paper-1")[0]
    scenario = base.replace(camera=dataclasses.replace(base.camera, latency_s=0.9))

    async def go():
        async with SimVehicle(scenario) as vehicle:
            result = await fly(vehicle, mission_config(scenario), max_frame_age_s=0.5)
            return result, vehicle.flying, vehicle.truth

    result, flying, truth = asyncio.run(go())
    assert not result.success and result.stale_frames > 10
    assert "camera frames have arrived" in result.reason and result.phase == "SEARCH"
    assert not flying and not truth.collided


class CorruptFrames(SimVehicle):
    """The real SITL vehicle whose video link garbles every 10th frame (a wrong-size, grey image)."""

    async def frames(self):
        from vehicles.base import Frame

        async for f in super().frames():
            if f.seq % 10 == 5:
                f = Frame(image=f.image[::2, ::2, 0].copy(), time_s=f.time_s, seq=f.seq)
            yield f


def test_corrupt_frames_are_counted_and_the_flight_goes_on():
    scenario = resolve("paper-1")[0]

    async def go():
        async with CorruptFrames(scenario) as vehicle:
            return await fly(vehicle, mission_config(scenario)), vehicle.truth

    result, truth = asyncio.run(go())
    assert result.success, result.reason
    assert result.extra["bad_frames"] > 10
    assert truth.passed_through and not truth.collided
