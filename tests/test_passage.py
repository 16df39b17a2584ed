"""The phase machine on scripted observations: every transition and every failsafe."""

import math

import pytest

from companion.config import MissionConfig
from companion.control.passage import Hold, Land, Move, PassageController, Phase, Takeoff, Turn, Velocity
from tests.scripted import observation, telemetry
from vehicles.base import HOVER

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


def walk_to_align_exit() -> PassageController:
    c = started(Phase.ALIGN, 0.0)
    c.step(observation(1.6), TEL, 3.0)
    move = c.step(observation(1.6), TEL, 3.1)
    assert isinstance(move, Move)
    c.action_done(10.0)
    assert isinstance(c.step(None, TEL, 10.0), Turn)
    c.action_done(14.0)
    assert c.phase is Phase.ALIGN_EXIT
    return c


def test_takeoff_then_search_holds_then_yaws():
    c = started()
    assert c.vision == "entrance"
    assert c.step(None, TEL, 2.5).command == HOVER
    d = c.step(None, TEL, 3.5)
    assert isinstance(d, Velocity)
    assert d.command.yaw_rate_rad_s == pytest.approx(math.radians(20))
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
    assert cmd.forward_m_s == pytest.approx(0.4 * (1 - 0.1 / 0.5), rel=0.02)
    # Eq. 12, P term, plus the orbit feed-forward that keeps the entrance in place while yawing.
    assert cmd.right_m_s == pytest.approx(0.68 * 0.1 - cmd.yaw_rate_rad_s * c.info.depth_m, rel=0.05)
    assert cmd.down_m_s == pytest.approx(1.06 * -0.05, rel=0.05)   # target above: climb
    assert cmd.yaw_rate_rad_s > 0                                 # trapezoid says: yaw right
    assert c.info.depth_m == pytest.approx(3.0, rel=0.02)  # Eq. 7 reads ~1 % long at 10 deg of yaw


def test_align_closer_than_the_band_backs_off_and_inside_band_stops():
    c = started(Phase.ALIGN)
    assert c.step(observation(1.2), TEL, 2.2).command.forward_m_s == pytest.approx(-0.4)
    assert c.step(observation(1.52), TEL, 2.3).command.forward_m_s == pytest.approx(-0.08)
    assert c.step(observation(1.60, right_m=0.05), TEL, 2.4).command.forward_m_s == 0.0
    assert c.phase is Phase.ALIGN  # 5 cm off: not aligned


def test_aligned_needs_consecutive_frames_then_enters_through_the_centre():
    c = started(Phase.ALIGN)
    c.step(observation(1.6, right_m=0.01), TEL, 3.0)
    c.step(observation(1.6, right_m=0.03), TEL, 3.1)  # breaks the run
    c.step(observation(1.6, right_m=0.01, down_m=-0.01), TEL, 3.2)
    assert c.phase is Phase.ALIGN
    move = c.step(observation(1.6, right_m=0.01, down_m=-0.01), TEL, 3.3)
    assert c.phase is Phase.ENTER and c.vision == "none"
    assert isinstance(move, Move)
    assert move.forward_m == pytest.approx(1.6 + 0.825, abs=1e-3)  # to exit_depth_m inside the box
    assert (move.right_m, move.down_m) == pytest.approx((0.01, -0.01), abs=1e-4)
    with pytest.raises(RuntimeError):
        c.step(None, TEL, 3.4)  # the move is pending


def test_yaw_threshold_blocks_entering():
    c = started(Phase.ALIGN)
    for k in range(5):
        c.step(observation(1.6, yaw_rad=math.radians(25)), TEL, 3.0 + 0.1 * k)
    assert c.phase is Phase.ALIGN
    assert abs(c.info.yaw_error_px) > CFG.thresholds.psi_t_px


def test_full_mission_sequence_succeeds():
    c = walk_to_align_exit()
    assert c.vision == "exit"
    d = c.step(observation(1.2, source="homography"), TEL, 14.1)
    assert d.command.forward_m_s > 0 and d.command.yaw_rate_rad_s == 0.0  # no yaw control inside
    c.step(observation(0.83, source="homography"), TEL, 14.2)
    move = c.step(observation(0.83, source="homography"), TEL, 14.3)
    assert c.phase is Phase.EXIT
    assert move.forward_m == pytest.approx(0.83 + 0.5 + CFG.airframe.radius_m, abs=1e-3)
    c.action_done(20.0)
    assert c.phase is Phase.LAND and c.outcome.success
    assert isinstance(c.step(None, TEL, 20.0), Land)
    c.action_done(22.0)
    assert c.finished
    phases = [p for p, _ in c.phase_log]
    assert phases == [Phase.TAKEOFF, Phase.SEARCH, Phase.ALIGN, Phase.ENTER, Phase.TURN, Phase.ALIGN_EXIT,
                      Phase.EXIT, Phase.LAND]


def test_end_action_hold():
    from dataclasses import replace

    c = PassageController(replace(CFG, end_action="hold"))
    c.step(None, TEL, 0.0)
    c.phase = Phase.EXIT
    c._exit = (0.8, 0.0, 0.0)
    c.pending = Move(1.0, 0, 0, 0.3)
    c.action_done(5.0)
    assert c.phase is Phase.HOLD
    assert isinstance(c.step(None, TEL, 5.0), Hold)


def test_turn_is_half_a_turn_whatever_pnp_says():
    from dataclasses import replace

    from companion.vision.observation import WindowPose

    c = started(Phase.ALIGN)
    pose = WindowPose(center_cam_m=(0, 0, 1.6), normal_yaw_rad=math.radians(7), rvec=(0, 0, 0), reprojection_px=0.1)
    obs = replace(observation(1.6), pose=pose)  # IPPE's ambiguous yaw near square-on views is not trusted
    c.step(obs, TEL, 3.0)
    c.step(obs, TEL, 3.1)
    c.action_done(9.0)
    turn = c.step(None, TEL, 9.0)
    assert turn.yaw_rad == pytest.approx(math.pi)
    assert turn.rate_rad_s == pytest.approx(math.radians(90))


def test_lost_entrance_grace_then_hover_then_back_off_and_search():
    c = started(Phase.ALIGN)
    c.step(observation(2.5, right_m=0.2), TEL, 3.0)
    d = c.step(None, TEL, 3.1)  # inside the grace period: keep the lateral command, no forward
    assert d.command.forward_m_s == 0.0 and d.command.right_m_s > 0.1
    assert c.step(None, TEL, 3.7).command == HOVER  # after lost_hold_after_s
    back = c.step(None, TEL, 3.1 + CFG.timeouts.lost_abort_after_s + 0.01)
    assert isinstance(back, Move) and back.forward_m == pytest.approx(-0.4)
    c.action_done(10.0)
    assert c.phase is Phase.SEARCH


def test_lost_too_often_lands():
    c = started(Phase.ALIGN)
    t = 3.0
    for _ in range(2):  # ControllerSettings.max_reacquire
        c.step(None, TEL, t)
        back = c.step(None, TEL, t + 5.1)
        assert isinstance(back, Move)
        c.action_done(t + 6.0)
        c.step(observation(2.0), TEL, t + 6.1)
        assert c.phase is Phase.ALIGN
        t += 7.0
    c.step(None, TEL, t)
    assert isinstance(c.step(None, TEL, t + 5.1), Land)
    assert not c.outcome.success and "lost" in c.outcome.reason


def test_lost_inside_the_box_lands():
    c = walk_to_align_exit()
    c.step(None, TEL, 14.1)
    d = c.step(None, TEL, 14.1 + CFG.timeouts.lost_abort_after_s + 0.01)
    assert isinstance(d, Land)
    assert not c.outcome.success and "inside the box" in c.outcome.reason


def test_align_timeout_and_mission_timeout():
    c = started(Phase.ALIGN)
    d = c.step(observation(3.0), TEL, 2.1 + CFG.timeouts.align_s + 0.1)
    assert isinstance(d, Land) and "ALIGN took longer" in c.outcome.reason
    c2 = started(Phase.SEARCH)
    c2.step(observation(3.0), TEL, 10.0)
    d2 = c2.step(observation(3.0), TEL, CFG.timeouts.mission_s + 1.0)
    assert isinstance(d2, Land) and "mission" in c2.outcome.reason


def test_failed_action_lands():
    c = started(Phase.ALIGN)
    c.step(observation(1.6), TEL, 3.0)
    c.step(observation(1.6), TEL, 3.1)
    c.action_failed(4.0, RuntimeError("odometry lost"))
    assert c.phase is Phase.LAND and not c.outcome.success
    assert "Move failed: odometry lost" in c.outcome.reason
    assert isinstance(c.step(None, TEL, 4.1), Land)
    c.action_failed(5.0, RuntimeError("motor"))
    assert c.finished and not c.outcome.success
