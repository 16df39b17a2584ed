"""The scenario catalogue: named scenarios and name resolution for the command line.

* ``paper-1`` ... ``paper-4``: the paper's four start positions (0, 0, -0.4), (0, 1.5, -0.4),
  (0, -1.5, -0.4), (0, 1.5, -2) with yaw 0;
* ``paper-5`` / ``paper-6``: (1.25, 0, -0.4) with yaw -20 deg / +20 deg (NED yaw, clockwise-positive);
* ``paper``: all six; ``default``: ``paper-1``;
* every packaged ``sitl/scenarios/NAME.toml`` by its stem;
* :func:`resolve` also takes ``random`` (:func:`sitl.scenarios.randomise.random_scenarios`), ``hard``
  (:func:`sitl.scenarios.hard.hard_scenarios`), ``dark`` (the hard family in a dark room,
  :func:`sitl.scenarios.hard.dark_room_scenarios`), ``rig`` (the hard family flown by another rig: camera,
  mount, airframe and entrance, :func:`sitl.scenarios.hard.rig_scenarios`) and TOML paths.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

from companion.errors import ConfigError
from sitl.scenarios.hard import dark_room_scenarios, hard_scenarios, rig_scenarios
from sitl.scenarios.randomise import random_scenarios
from sitl.scenarios.schema import LightingConfig, Scenario, StartPose, TextureConfig, load

__all__ = ["PAPER_STARTS", "builtin", "builtin_names", "resolve"]

#: The paper's six initial conditions: name -> (position NED, yaw).
PAPER_STARTS: dict[str, tuple[tuple[float, float, float], float]] = {
    "paper-1": ((0.0, 0.0, -0.4), 0.0),
    "paper-2": ((0.0, 1.5, -0.4), 0.0),
    "paper-3": ((0.0, -1.5, -0.4), 0.0),
    "paper-4": ((0.0, 1.5, -2.0), 0.0),
    "paper-5": ((1.25, 0.0, -0.4), math.radians(-20.0)),
    "paper-6": ((1.25, 0.0, -0.4), math.radians(20.0)),
}

_PACKAGED = Path(__file__).resolve().parent


def builtin_names() -> list[str]:
    """Every name :func:`builtin` accepts (plus packaged ``sitl/scenarios/*.toml`` stems)."""
    names = ["default", "paper", *PAPER_STARTS]
    if _PACKAGED.is_dir():
        names += sorted(p.stem for p in _PACKAGED.glob("*.toml") if p.stem not in names)
    return names


def _paper(name: str) -> Scenario:
    pos, yaw = PAPER_STARTS[name]
    index = int(name.split("-")[1])
    return Scenario(name=name, seed=index, start=StartPose(position_ned_m=pos, yaw_rad=yaw),
                    lighting=LightingConfig(seed=index), textures=TextureConfig(seed=index))


def builtin(name: str) -> list[Scenario]:
    """The named scenario(s): ``paper-1`` .. ``paper-6``, ``paper`` (all six), ``default`` (= paper-1), or a
    packaged ``sitl/scenarios/NAME.toml``."""
    if name == "paper":
        return [_paper(n) for n in PAPER_STARTS]
    if name in PAPER_STARTS:
        return [_paper(name)]
    if name == "default":
        return [dataclasses.replace(_paper("paper-1"), name="default")]
    packaged = _PACKAGED / f"{name}.toml"
    if packaged.is_file():
        return [load(packaged)]
    raise ConfigError(f"unknown scenario {name!r}; known: {', '.join(builtin_names())}, 'random', "
                      f"or a path to a .toml file")



def resolve(name_or_path: str | Path, trials: int = 1, seed: int = 0) -> list[Scenario]:
    """Scenarios for the CLI: ``random``, ``hard``, ``dark`` or ``rig`` (``trials`` draws from ``seed``), a
    built-in name, a packaged name or a TOML path.  For a fixed scenario with ``trials > 1`` the copies differ
    only in ``seed`` (gusts, noise, odometry drift, turbulence, frame drops), set to ``seed + k`` ... and
    named ``NAME#k``.
    """
    if not isinstance(trials, int) or trials < 1:
        raise ConfigError(f"trials must be a whole number >= 1, got {trials!r}")
    text = str(name_or_path)
    if text == "random":
        return random_scenarios(trials, seed)
    if text == "hard":
        return hard_scenarios(trials, seed)
    if text == "dark":
        return dark_room_scenarios(trials, seed)
    if text == "rig":
        return rig_scenarios(trials, seed)
    path = Path(text)
    if text.endswith(".toml") or path.is_file():
        base = [load(path)]
    else:
        base = builtin(text)
    if trials == 1:
        return base
    out = []
    for sc in base:
        for k in range(trials):
            out.append(dataclasses.replace(sc, name=f"{sc.name}#{k}", seed=(sc.seed + seed + k) % 2**63))
    return out
