"""SITL scenarios: the schema and its TOML (:mod:`.schema`), the named catalogue (:mod:`.catalogue`) and
the seeded random generator (:mod:`.randomise`); every name is importable from here.

Packaged scenario files (``sitl/scenarios/*.toml``) are named by their stem.  A leaf of ``sitl``: it uses
numpy, the standard library and companion's shared leaves (config, geometry, tomlio, validators, errors).
"""

from sitl.scenarios.catalogue import PAPER_STARTS, builtin, builtin_names, resolve
from sitl.scenarios.hard import (DARK_ROOM_ALBEDO, HARD_RANGES, RIG_RANGES, dark_room_scenarios, hard_scenarios,
                                 rig_scenarios)
from sitl.scenarios.randomise import RANDOM_START_REGION, entrance_in_view, random_scenarios
from sitl.scenarios.schema import (
    AeroConfig,
    BoxPlacement,
    CameraConfig,
    LightingConfig,
    OdometryConfig,
    PhysicsConfig,
    RoomConfig,
    Scenario,
    StartPose,
    TextureConfig,
    VehicleConfig,
    WindConfig,
    dumps,
    load,
    loads,
    save,
    upgrade,
)

__all__ = [
    "AeroConfig",
    "BoxPlacement",
    "HARD_RANGES",
    "CameraConfig",
    "DARK_ROOM_ALBEDO",
    "RIG_RANGES",
    "LightingConfig",
    "OdometryConfig",
    "PAPER_STARTS",
    "PhysicsConfig",
    "RANDOM_START_REGION",
    "RoomConfig",
    "Scenario",
    "StartPose",
    "TextureConfig",
    "VehicleConfig",
    "WindConfig",
    "builtin",
    "builtin_names",
    "dark_room_scenarios",
    "dumps",
    "hard_scenarios",
    "rig_scenarios",
    "entrance_in_view",
    "load",
    "loads",
    "random_scenarios",
    "resolve",
    "save",
    "upgrade",
]
