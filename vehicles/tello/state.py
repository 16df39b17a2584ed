"""Tello state datagrams (UDP 8890, 10 Hz): SDK 1.3 and SDK 2.0/3.0 text parsed into :class:`TelloState`.

    pitch:0;roll:-1;yaw:0;vgx:0;vgy:0;vgz:0;templ:46;temph:49;tof:10;h:0;bat:100;baro:18.92;time:0;
    agx:-12.00;agy:16.00;agz:-993.00;\\r\\n                       (SDK 1.3; SDK 2.0 prefixes mid, x, y, z, mpry)

:func:`parse_state` is pure and strict: a datagram that is not ASCII, lacks one of the fields every
firmware sends, repeats a field or holds a value that is not a number in its physical range raises
:class:`StateParseError` (the receiver counts it and keeps the previous state).  Unknown extra fields are
ignored, so newer firmware still parses.

Units as the drone sends them: degrees, dm/s (``vgx`` .. ``vgz``), cm (``tof``, ``h``), %, m (``baro``),
s (``time``), 0.001 g (``agx`` .. ``agz``).  Frames [from the SDK guides and users, not documented
precisely]: attitude from the startup NED frame (yaw positive clockwise from above, pitch nose-up, roll
right-wing-down); velocities in the startup frame (x the initial heading, y right, z down).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.errors import PassageError

#: Fields every firmware sends, with their plausible range (anything outside is a corrupt datagram).
_REQUIRED: dict[str, tuple[float, float]] = {
    "pitch": (-180, 180), "roll": (-180, 180), "yaw": (-360, 360),
    "vgx": (-200, 200), "vgy": (-200, 200), "vgz": (-200, 200),
    "templ": (-60, 150), "temph": (-60, 150), "tof": (0, 65535), "h": (-10000, 10000),
    "bat": (0, 100), "baro": (-1000, 10000), "time": (0, 1e6),
    "agx": (-20000, 20000), "agy": (-20000, 20000), "agz": (-20000, 20000),
}
#: Optional SDK 2.0+ mission-pad fields (integers; ``mpry`` is "p,r,y").
_OPTIONAL_INT = ("mid", "x", "y", "z")
_MAX_LEN = 1024
#: ToF readings at or above this (6553 on some firmware) mean "no valid reading".
TOF_INVALID_CM = 6000


class StateParseError(PassageError, ValueError):
    """A state datagram that is not a well-formed Tello state line (counted and skipped)."""


@dataclass(frozen=True)
class TelloState:
    """One state datagram, in the drone's units (see the module docstring)."""

    pitch_deg: int
    roll_deg: int
    yaw_deg: int
    vgx_dm_s: int
    vgy_dm_s: int
    vgz_dm_s: int
    templ_c: int
    temph_c: int
    tof_cm: int
    h_cm: int
    bat_pct: int
    baro_m: float
    time_s: int
    agx_mg: float
    agy_mg: float
    agz_mg: float
    mid: int | None = None
    pad_x_cm: int | None = None
    pad_y_cm: int | None = None
    pad_z_cm: int | None = None
    mpry_deg: tuple[int, int, int] | None = None

    @property
    def sdk(self) -> str:
        """``"2.0"`` when the mission-pad fields are present, else ``"1.3"``."""
        return "2.0" if self.mid is not None else "1.3"

    @property
    def tof_m(self) -> float | None:
        """ToF distance to the floor in metres, None when the sensor has no valid reading."""
        return None if self.tof_cm >= TOF_INVALID_CM else self.tof_cm / 100.0


def _number(key: str, text: str, integer: bool) -> float:
    try:
        value = float(text)
    except ValueError:
        raise StateParseError(f"state field {key}={text!r} is not a number") from None
    if not math.isfinite(value):
        raise StateParseError(f"state field {key}={text!r} is not finite")
    if integer and value != int(value):
        raise StateParseError(f"state field {key}={text!r} must be a whole number")
    return value


def parse_state(data: bytes | str) -> TelloState:
    """Parse one state datagram (see the module docstring); raise :class:`StateParseError` if malformed."""
    if isinstance(data, bytes):
        if len(data) > _MAX_LEN:
            raise StateParseError(f"state datagram of {len(data)} bytes is too long")
        try:
            text = data.decode("ascii")
        except UnicodeDecodeError:
            raise StateParseError("state datagram is not ASCII") from None
    else:
        text = data
    text = text.strip()
    if not text:
        raise StateParseError("empty state datagram")
    fields: dict[str, str] = {}
    for part in text.split(";"):
        part = part.strip()
        if not part:
            continue
        key, sep, value = part.partition(":")
        if not sep or not key:
            raise StateParseError(f"state fragment {part[:40]!r} is not key:value")
        if key in fields:
            raise StateParseError(f"state field {key!r} appears twice")
        fields[key] = value
    missing = [k for k in _REQUIRED if k not in fields]
    if missing:
        raise StateParseError(f"state datagram lacks {', '.join(missing)} (truncated?)")
    values: dict[str, float] = {}
    for key, (lo, hi) in _REQUIRED.items():
        v = _number(key, fields[key], integer=key not in ("baro", "agx", "agy", "agz"))
        if not lo <= v <= hi:
            raise StateParseError(f"state field {key}={fields[key]!r} is outside {lo} .. {hi}")
        values[key] = v
    pad: dict[str, int | None] = {k: None for k in _OPTIONAL_INT}
    for key in _OPTIONAL_INT:
        if key in fields:
            v = _number(key, fields[key], integer=True)
            if abs(v) > 100000:
                raise StateParseError(f"state field {key}={fields[key]!r} is out of range")
            pad[key] = int(v)
    mpry = None
    if "mpry" in fields:
        parts = fields["mpry"].split(",")
        if len(parts) != 3:
            raise StateParseError(f"state field mpry={fields['mpry']!r} must be p,r,y")
        mpry = tuple(int(_number("mpry", p, integer=True)) for p in parts)  # type: ignore[assignment]
    i = {k: int(v) for k, v in values.items()}
    return TelloState(
        pitch_deg=i["pitch"], roll_deg=i["roll"], yaw_deg=i["yaw"],
        vgx_dm_s=i["vgx"], vgy_dm_s=i["vgy"], vgz_dm_s=i["vgz"],
        templ_c=i["templ"], temph_c=i["temph"], tof_cm=i["tof"], h_cm=i["h"], bat_pct=i["bat"],
        baro_m=values["baro"], time_s=i["time"],
        agx_mg=values["agx"], agy_mg=values["agy"], agz_mg=values["agz"],
        mid=pad["mid"], pad_x_cm=pad["x"], pad_y_cm=pad["y"], pad_z_cm=pad["z"], mpry_deg=mpry,
    )


__all__ = ["StateParseError", "TelloState", "TOF_INVALID_CM", "parse_state"]
