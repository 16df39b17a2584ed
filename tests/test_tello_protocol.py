"""SI to Tello SDK commands (rc, moves, turns) and reply classes, with the config's rc calibration."""

from __future__ import annotations

import math

import pytest

from vehicles.tello import protocol as P


def test_rc_uses_the_documented_calibration_and_axis_order():
    # rc 100 = 1.0 m/s and 100 deg/s; a = right, b = forward, c = up, d = yaw clockwise
    assert P.rc_command(0.4, -0.2, -0.3, math.radians(50)) == "rc -20 40 30 50"
    assert P.rc_command(0.0, 0.0, 0.25, -math.radians(10)) == "rc 0 0 -25 -10"
    assert P.rc_values(5.0, -5.0, 5.0, 10.0) == (-100, 100, -100, 100)   # clamped
    assert P.rc_command(0.0, 0.0, 0.0, 0.0) == "rc 0 0 0 0"


def test_moves_become_single_axis_commands_or_go():
    assert P.move_commands(1.0, 0.0, 0.0, 0.4) == ["speed 40", "forward 100"]
    assert P.move_commands(0.0, -0.3, 0.0, 0.5) == ["speed 50", "left 30"]
    assert P.move_commands(0.0, 0.0, 0.25, 0.2) == ["speed 20", "down 25"]
    # go: x forward, y LEFT, z UP
    assert P.move_commands(2.4, 0.05, -0.03, 0.4) == ["go 240 -5 3 40"]
    assert P.move_commands(-1.2, 0.3, 0.1, 2.0) == ["go -120 -30 -10 100"]   # speed clamped to 100 cm/s
    assert P.move_commands(0.1, 0.1, 0.05, 0.4) is None                       # under 20 cm: rc instead
    assert P.move_commands(7.0, 0.0, 0.0, 0.4) == ["speed 40", "forward 350", "forward 350"]


def test_turns_in_one_to_360_degree_steps():
    assert P.turn_commands(math.pi) == ["cw 180"]
    assert P.turn_commands(-math.radians(90)) == ["ccw 90"]
    assert P.turn_commands(math.radians(450)) == ["cw 225", "cw 225"]
    assert P.turn_commands(math.radians(0.3)) == []


@pytest.mark.parametrize("reply,kind", [
    ("ok", "ok"), ("OK", "ok"), ("error", "error"), ("error Motor stop", "error"), ("out of range", "error"),
    ("unknown command: sdk?", "error"), ("error No valid imu", "error"), ("63", "value"), ("0dm", "value"),
    ("801mm", "value"), ("63~65C", "value"), ("TELLO", "value"),
])
def test_reply_classes(reply, kind):
    assert P.classify_reply(reply) == kind


def test_timeouts_grow_with_the_motion():
    assert P.move_timeout_s(2.0, 0, 0, 0.4) > 2.0 / 0.4
    assert P.turn_timeout_s(180) > 180 / P.TURN_RATE_DEG_S
