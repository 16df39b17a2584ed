"""The Tello SDK's text commands, built from SI values, and its replies classified (pure; no I/O).

SI in, Tello units out, here alone:

* :func:`rc_command`: body FRD m/s and rad/s to ``rc a b c d`` (-100..100) with the calibration of
  :data:`companion.config.TELLO_RC_FULL_SCALE_M_S` / ``_RAD_S`` (the one the paper's gains were converted
  with), a = right, b = forward, c = up, d = yaw clockwise;
* :func:`move_commands`: a move in the level frame to ``forward/back/left/right/up/down x`` (one axis) or
  ``go x y z speed`` (x forward, y left, z up), 20..500 cm; moves under 20 cm on every axis return None
  (the backend flies those with timed ``rc``);
* :func:`turn_commands`: an angle to ``cw``/``ccw`` in 1..360 degree steps.

:func:`classify_reply` sorts a reply into ok, a value or an error; :data:`KINDS` gives each command kind its
timeout and whether repeating it is harmless.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

from companion.config import TELLO_RC_FULL_SCALE_M_S, TELLO_RC_FULL_SCALE_RAD_S

#: The SDK's move range, cm, and speed range, cm/s.
MOVE_MIN_CM, MOVE_MAX_CM = 20, 500
SPEED_MIN_CM_S, SPEED_MAX_CM_S = 10, 100

_ERROR = re.compile(r"^(error\b.*|out of range.*|unknown command.*|.*\bnot\b.*joystick.*)$", re.IGNORECASE)


@dataclass(frozen=True)
class Kind:
    """How a command kind is waited for: reply timeout, whether a resend is harmless, how many tries.

    A harmless kind is sent up to ``tries`` times while its reply is lost; a motion up to ``tries`` times
    while the state shows the drone never started it."""

    timeout_s: float
    harmless: bool
    tries: int = 1


#: Command kinds.  Motions (takeoff, land, moves, turns) reply when they end; they are never resent
#: blindly (the backend checks the state first).  Settings and reads are fast and safe to repeat.
#: ``land`` gets more tries than the other motions: it is how every flight and every failure ends, and
#: with all its sends lost the drone hovers until its own 15 s auto-land.
KINDS: dict[str, Kind] = {
    "setup": Kind(timeout_s=0.6, harmless=True, tries=6),      # command, streamon, streamoff, speed
    "read": Kind(timeout_s=0.5, harmless=True, tries=6),       # battery?, sdk?, ...
    "takeoff": Kind(timeout_s=20.0, harmless=False, tries=3),
    "land": Kind(timeout_s=15.0, harmless=False, tries=6),
    "move": Kind(timeout_s=0.0, harmless=False, tries=3),      # timeout computed from distance and speed
    "turn": Kind(timeout_s=0.0, harmless=False, tries=3),      # timeout computed from the angle
}
#: Tello yaw rate during cw/ccw (not settable in the SDK; used for the timeout only).
TURN_RATE_DEG_S = 60.0


def _rc_value(x: float, full_scale: float) -> int:
    return int(max(-100, min(100, round(100.0 * x / full_scale))))


def rc_values(forward_m_s: float, right_m_s: float, down_m_s: float, yaw_rate_rad_s: float) -> tuple[int, int, int, int]:
    """``(a, b, c, d)`` = (right, forward, up, yaw clockwise), each -100..100."""
    return (_rc_value(right_m_s, TELLO_RC_FULL_SCALE_M_S), _rc_value(forward_m_s, TELLO_RC_FULL_SCALE_M_S),
            _rc_value(-down_m_s, TELLO_RC_FULL_SCALE_M_S), _rc_value(yaw_rate_rad_s, TELLO_RC_FULL_SCALE_RAD_S))


def rc_command(forward_m_s: float, right_m_s: float, down_m_s: float, yaw_rate_rad_s: float) -> str:
    a, b, c, d = rc_values(forward_m_s, right_m_s, down_m_s, yaw_rate_rad_s)
    return f"rc {a} {b} {c} {d}"


def speed_cm_s(speed_m_s: float) -> int:
    """A move speed in the SDK's 10..100 cm/s (clamped)."""
    return int(max(SPEED_MIN_CM_S, min(SPEED_MAX_CM_S, round(speed_m_s * 100.0))))


def move_commands(forward_m: float, right_m: float, down_m: float, speed_m_s: float) -> list[str] | None:
    """The SDK commands for a move in the level frame; None if every axis is under 20 cm.

    One axis: ``forward x`` ... (preceded by ``speed s``); several: ``go x y z s`` (y left, z up).  Moves
    longer than 500 cm on an axis are split into equal steps.
    """
    cm = [int(round(forward_m * 100)), int(round(-right_m * 100)), int(round(-down_m * 100))]  # x fwd, y left, z up
    if all(abs(c) < MOVE_MIN_CM for c in cm):
        return None
    speed = speed_cm_s(speed_m_s)
    steps = max(1, math.ceil(max(abs(c) for c in cm) / MOVE_MAX_CM))
    part = [c / steps for c in cm]
    nonzero = [i for i, c in enumerate(cm) if c != 0]
    if len(nonzero) == 1:
        i = nonzero[0]
        word = (("forward", "back"), ("left", "right"), ("up", "down"))[i][0 if cm[i] > 0 else 1]
        return [f"speed {speed}"] + [f"{word} {int(round(abs(part[i])))}"] * steps
    return [f"go {int(round(part[0]))} {int(round(part[1]))} {int(round(part[2]))} {speed}"] * steps


def move_timeout_s(forward_m: float, right_m: float, down_m: float, speed_m_s: float) -> float:
    dist = math.sqrt(forward_m ** 2 + right_m ** 2 + down_m ** 2)
    return 2.0 * dist / max(speed_cm_s(speed_m_s) / 100.0, 0.1) + 5.0


def turn_commands(yaw_rad: float) -> list[str]:
    """``cw x`` / ``ccw x`` (1..360 degrees each) for a turn, positive clockwise; [] under half a degree."""
    deg = math.degrees(yaw_rad)
    total = int(round(abs(deg)))
    if total < 1:
        return []
    word = "cw" if deg > 0 else "ccw"
    steps = math.ceil(total / 360)
    base, extra = divmod(total, steps)
    return [f"{word} {base + (1 if k < extra else 0)}" for k in range(steps)]


def turn_timeout_s(degrees: float) -> float:
    return 2.0 * abs(degrees) / TURN_RATE_DEG_S + 5.0


def classify_reply(text: str) -> str:
    """``"ok"``, ``"error"`` (``error ...``, ``out of range``, ``unknown command: x``) or ``"value"``
    (anything else: a read's answer such as ``63``, ``0dm``, ``801mm``, ``63~65C``, ``TELLO``)."""
    t = text.strip()
    if t.lower() == "ok":
        return "ok"
    if _ERROR.match(t):
        return "error"
    return "value"


__all__ = ["KINDS", "Kind", "MOVE_MAX_CM", "MOVE_MIN_CM", "classify_reply", "move_commands", "move_timeout_s",
           "rc_command", "rc_values", "speed_cm_s", "turn_commands", "turn_timeout_s"]
