"""One TOML file for everything: the mission (camera, geometry, thresholds, gains, limits, timeouts),
the vehicle (URL and camera source) and the outputs (video, MCAP, live view).

The mission's tables sit at the top level, exactly as :func:`companion.config.load_config` reads them
(``[camera]``, ``[window]``, ``[box]``, ``[airframe]``, ``[thresholds]``, ``[gains.y]`` ...,
``[limits]``, ``[timeouts]``, ``end_action``); two more tables are read here:

* ``[vehicle]``: ``url`` (``sim``, ``tello``, ``tello://HOST:PORT``, a MAVSDK URL ...), ``camera`` (camera
  SOURCE for vehicles without their own: a V4L2 device, a stream URL, ``picamera2``; empty: none);
* ``[output]``: ``video``, ``mcap``, ``live``, ``live_port``, ``live_host``.

:func:`load_settings` reads a file, keys left out keep their defaults; :func:`check_settings` names every
bad key of a file at once (``companion config check FILE``), not only the first.
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from companion.config import NON_MISSION_TABLES, MissionConfig
from companion.errors import ConfigError
from companion.tomlio import _convert, from_dict, read_toml, to_dict
from companion.validators import require


@dataclass(frozen=True)
class VehicleSettings:
    """The vehicle to fly: its URL and, for vehicles without a camera of their own, the camera source."""

    url: str = "sim"
    camera: str = ""

    def __post_init__(self) -> None:
        require(bool(self.url.strip()), "vehicle.url must not be empty (e.g. \"sim\" or \"tello\")")


@dataclass(frozen=True)
class OutputSettings:
    """What a flight writes and serves besides log.jsonl, plots.png and summary.json."""

    video: bool = True
    mcap: bool = True
    live: bool = False
    live_port: int = 8765
    live_host: str = "127.0.0.1"

    def __post_init__(self) -> None:
        require(0 <= self.live_port <= 65535, f"output.live_port must be 0..65535, got {self.live_port}")
        require(bool(self.live_host.strip()), "output.live_host must not be empty (127.0.0.1: this machine only)")


@dataclass(frozen=True)
class Settings:
    """Everything one config file says."""

    mission: MissionConfig = field(default_factory=MissionConfig)
    vehicle: VehicleSettings = field(default_factory=VehicleSettings)
    output: OutputSettings = field(default_factory=OutputSettings)

    def to_dict(self) -> dict[str, Any]:
        """Plain data in the file's own layout (mission tables at the top level)."""
        return {**to_dict(self.mission), "vehicle": to_dict(self.vehicle), "output": to_dict(self.output)}


_TABLES = {"vehicle": VehicleSettings, "output": OutputSettings}
assert set(_TABLES) == set(NON_MISSION_TABLES)


def settings_from_dict(data: Mapping[str, Any], source: str = "<config>") -> Settings:
    """:class:`Settings` from plain data in the file's layout; the first bad key raises ConfigError."""
    problems = check_data(data)
    if problems:
        raise ConfigError(f"{source}: {problems[0]}" + (f" (and {len(problems) - 1} more problems: "
                                                        f"companion config check {source})" if len(problems) > 1 else ""))
    rest = {k: v for k, v in data.items() if k not in _TABLES}
    return Settings(from_dict(MissionConfig, rest),
                    *(from_dict(cls, data.get(name, {}), prefix=name) for name, cls in _TABLES.items()))


def load_settings(path: str | Path | None) -> Settings:
    """The settings of a TOML file (None: all defaults)."""
    if path is None:
        return Settings()
    return settings_from_dict(read_toml(path), str(path))


def _problems(cls: type, data: Any, prefix: str) -> list[str]:
    """Every problem of ``data`` as the dataclass ``cls`` (unknown keys, types, values), in file order."""
    where = f"[{prefix}]" if prefix else "the top level"
    if not isinstance(data, Mapping):
        return [f"{prefix} must be a table, got {type(data).__name__}"]
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    out: list[str] = []
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        full = f"{prefix}.{key}" if prefix else key
        if key not in names:
            out.append(f"{full}: unknown key in {where}; known keys: {', '.join(sorted(names))}")
            continue
        tp = hints[key]
        if dataclasses.is_dataclass(tp) and isinstance(tp, type):
            sub = _problems(tp, value, full)
            out.extend(sub)
            if not sub:
                kwargs[key] = from_dict(tp, value, prefix=full)
            continue
        try:
            kwargs[key] = _convert(tp, value, full)
        except ConfigError as exc:
            out.append(str(exc))
    # values the dataclass refuses: all the good keys together; when that fails, each key alone on the
    # defaults, to name every bad one (an error is put on a key only if it names it), else the whole error
    if out and not kwargs:
        return out
    try:
        cls(**kwargs)
    except (ConfigError, TypeError, ValueError) as whole:
        single = []
        for key, value in kwargs.items():
            if dataclasses.is_dataclass(value):
                continue
            try:
                cls(**{key: value})
            except (ConfigError, TypeError, ValueError) as exc:
                if key in str(exc):
                    single.append(f"in {where}: {exc}")
        out.extend(single or [f"in {where}: {whole}"])
    return out


def check_data(data: Mapping[str, Any]) -> list[str]:
    """Every problem of a whole config file's data (empty: the file is good)."""
    out = _problems(MissionConfig, {k: v for k, v in data.items() if k not in _TABLES}, "")
    for name, cls in _TABLES.items():
        if name in data:
            out.extend(_problems(cls, data[name], name))
    return out


def check_settings(path: str | Path) -> list[str]:
    """Every problem of the config file ``path`` (a missing file or a TOML syntax error is one problem)."""
    try:
        data = read_toml(path)
    except ConfigError as exc:
        return [str(exc)]
    return check_data(data)
