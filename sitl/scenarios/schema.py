"""The scenario schema: everything that defines one simulated flight, as frozen dataclasses, and its TOML.

A :class:`Scenario` holds the start pose, the box (size and pose), its entrance (``window``), the room,
the vehicle's dynamics, the camera (model, tilt, rate, latency, noise, blur, exposure), lighting and
texture seeds, wind and gusts, the proximity-aerodynamics switches, the odometry drift, the physics
rates, a time limit and the random seed.  A run is reproducible from its TOML file alone (:func:`dumps`
writes every value; :func:`load` fills what a file leaves out with the defaults and rejects unknown keys
with a ``ConfigError`` naming the key).  Tables are one level deep except where a part has a part
(``[camera.model]``, ``[vehicle.airframe]``); the old ``[box.box]``/``[box.window]`` layout still loads
(:func:`upgrade`, with a logged warning).

Units: metres, seconds, radians (keys say ``_m``, ``_s``, ``_rad``; no degrees in files), pixel values in
0..255 digital numbers (``_dn``).  Positions are world NED (see :mod:`sitl.world`).
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from companion.config import Airframe, Box, Window
from companion.errors import ConfigError
from companion.geometry import PAPER_CAMERA, CameraModel
from companion.tomlio import dumps_toml, from_dict, to_dict
from companion.tomlio import load as _load_toml
from companion.tomlio import loads as _loads_toml
from companion.validators import (
    check_finite,
    check_nonnegative,
    check_positive,
    check_probability,
    check_seed,
    require,
)

__all__ = [
    "AeroConfig",
    "BoxPlacement",
    "CameraConfig",
    "LightingConfig",
    "OdometryConfig",
    "PhysicsConfig",
    "RoomConfig",
    "Scenario",
    "StartPose",
    "TextureConfig",
    "VehicleConfig",
    "WindConfig",
    "dumps",
    "load",
    "loads",
    "save",
    "upgrade",
]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class StartPose:
    """The hover pose after take-off (world NED).  The vehicle spawns landed on the floor under it.

    ``takeoff_height_m`` is the height above the floor that ``takeoff()`` climbs to by default; None means
    ``-position_ned_m[2]`` (the start's own height).
    """

    position_ned_m: tuple[float, float, float] = (0.0, 0.0, -0.4)
    yaw_rad: float = 0.0
    takeoff_height_m: float | None = None

    def __post_init__(self) -> None:
        for i, v in enumerate(self.position_ned_m):
            check_finite(f"start.position_ned_m[{i}]", v)
        check_finite("start.yaw_rad", self.yaw_rad)
        require(self.position_ned_m[2] < 0, "start.position_ned_m[2] (down) must be < 0: the hover pose is "
             "above the floor (z = 0)")
        if self.takeoff_height_m is not None:
            check_positive("start.takeoff_height_m", self.takeoff_height_m)

    @property
    def height_m(self) -> float:
        """The take-off height above the floor."""
        return -self.position_ned_m[2] if self.takeoff_height_m is None else self.takeoff_height_m


@dataclass(frozen=True)
class BoxPlacement:
    """The box: its size (as ``companion.config.Box``: :attr:`shape`) and where it stands.

    ``width_m`` across the entrance axis, ``height_m`` up, ``depth_m`` along it, walls ``wall_thickness_m``.
    ``front_x_m`` is the world x of the front (entrance) face's outer plane, ``center_y_m`` the world y of
    the entrance centre, ``entrance_height_m`` the entrance centre's height above the floor and
    ``yaw_rad`` the box's heading (the direction it is entered along, NED yaw about the entrance centre).
    The box's bottom rests on a stand (a solid block) from the floor up when ``stand``.
    """

    width_m: float = 0.75
    height_m: float = 0.75
    depth_m: float = 1.20
    wall_thickness_m: float = 0.01
    front_x_m: float = 3.5
    center_y_m: float = 0.0
    entrance_height_m: float = 1.0
    yaw_rad: float = 0.0
    stand: bool = True

    def __post_init__(self) -> None:
        self.shape  # noqa: B018 - companion.config.Box checks the sizes (errors name box.<key>)
        for n in ("front_x_m", "center_y_m", "yaw_rad"):
            check_finite(f"box.{n}", getattr(self, n))
        check_positive("box.entrance_height_m", self.entrance_height_m)
        require(self.entrance_height_m >= self.height_m / 2,
             f"box.entrance_height_m ({self.entrance_height_m}) must be >= half the box height "
             f"({self.height_m / 2}): the box cannot sink into the floor")

    @property
    def shape(self) -> Box:
        """The box's size as the mission config has it (``MissionConfig.box``)."""
        return Box(self.width_m, self.height_m, self.depth_m, self.wall_thickness_m)


@dataclass(frozen=True)
class RoomConfig:
    """The room around the box: floor at z = 0, walls at x_min/x_max and y = +-half_width, a ceiling."""

    x_min_m: float = -2.5
    x_max_m: float = 7.0
    half_width_m: float = 4.0
    height_m: float = 3.0

    def __post_init__(self) -> None:
        for n in ("x_min_m", "x_max_m"):
            check_finite(f"room.{n}", getattr(self, n))
        check_positive("room.half_width_m", self.half_width_m)
        check_positive("room.height_m", self.height_m)
        require(self.x_max_m - self.x_min_m > 1.0, "room.x_max_m must be at least 1 m beyond room.x_min_m")


@dataclass(frozen=True)
class VehicleConfig:
    """A Tello-class quad and its inner loop (velocity -> attitude -> thrust/torques).

    The airframe (hull for contacts) is ``airframe`` (17 x 17 cm with guards, 5 cm tall).  Rotor centres are
    at (+-rotor_offset_m, +-rotor_offset_m) in the body, their discs ``prop_height_m`` above the body
    centre.  ``velocity_time_constant_s`` is the designed first-order time constant of the velocity loop.
    """

    airframe: Airframe = field(default_factory=Airframe)
    mass_kg: float = 0.08
    inertia_kg_m2: tuple[float, float, float] = (9.0e-5, 9.0e-5, 1.6e-4)
    prop_radius_m: float = 0.038
    rotor_offset_m: float = 0.042
    prop_height_m: float = 0.015
    velocity_time_constant_s: float = 0.4
    vertical_time_constant_s: float = 0.3
    yaw_rate_time_constant_s: float = 0.12
    attitude_time_constant_s: float = 0.06
    motor_time_constant_s: float = 0.02
    max_tilt_rad: float = math.radians(25.0)
    max_speed_m_s: float = 1.0
    max_vertical_speed_m_s: float = 0.8
    max_yaw_rate_rad_s: float = math.radians(100.0)
    max_thrust_to_weight: float = 2.0
    drag_n_per_m_s: float = 0.03
    vertical_drag_n_per_m_s: float = 0.05
    velocity_integral_gain: float = 1.0
    vertical_integral_gain: float = 2.5

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            if f.name in ("airframe", "inertia_kg_m2"):
                continue
            v = getattr(self, f.name)
            if f.name in ("drag_n_per_m_s", "vertical_drag_n_per_m_s", "velocity_integral_gain",
                          "vertical_integral_gain"):
                check_nonnegative(f"vehicle.{f.name}", v)
            else:
                check_positive(f"vehicle.{f.name}", v)
        for i, v in enumerate(self.inertia_kg_m2):
            check_positive(f"vehicle.inertia_kg_m2[{i}]", v)
        require(self.max_tilt_rad < math.radians(60), "vehicle.max_tilt_rad must be < 60 deg")
        require(self.max_thrust_to_weight > 1.2, "vehicle.max_thrust_to_weight must be > 1.2")
        require(self.rotor_offset_m + self.prop_radius_m <= self.airframe.size_m / 2 + 0.01,
             "vehicle: rotor_offset_m + prop_radius_m must fit inside the airframe (guards)")


@dataclass(frozen=True)
class CameraConfig:
    """The forward camera: intrinsics, mount, timing and the sensor model.

    * ``model``: pinhole intrinsics; the renderer maps fx, fy, cx, cy exactly (``sitl.render``).
    * ``tilt_rad``: pitched up (down if negative) from the body x axis; ``offset_m``: body FRD position.
    * ``fps``: exposure rate; ``latency_s``: exposure to delivery; ``latency_jitter_s``: uniform extra delay
      in [0, jitter); ``drop_prob``: probability a frame is never delivered.
    * ``noise_std_dn``: Gaussian sensor noise (0..255 scale).
    * ``motion_blur``: blur by the image motion during ``exposure_time_s``.
    * ``gain_jitter_std``: per-frame random exposure-gain change (log scale, random walk toward 1);
      ``auto_exposure`` (on by default, as on the Tello): a slow auto-exposure that drives the mean brightness
      toward ``auto_exposure_target_dn`` with ``auto_exposure_time_constant_s`` (gain limited to 0.25..4), so
      the dim inside of the box brightens after the vehicle enters.
    * ``blur_sigma_px``: Gaussian defocus blur (px, 0 off); ``jpeg_quality``: the frame is JPEG-compressed at
      this quality (1..100) as a video link would (the Tello's 720p stream at its bitrate is about quality
      50-70 at 480 x 360); 0 leaves it uncompressed.
    """

    model: CameraModel = field(default_factory=lambda: PAPER_CAMERA)
    tilt_rad: float = 0.0
    offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    fps: float = 30.0
    latency_s: float = 0.12
    latency_jitter_s: float = 0.0
    drop_prob: float = 0.0
    noise_std_dn: float = 2.0
    motion_blur: bool = False
    exposure_time_s: float = 0.012
    gain_jitter_std: float = 0.0
    auto_exposure: bool = True
    auto_exposure_target_dn: float = 110.0
    auto_exposure_time_constant_s: float = 0.6
    blur_sigma_px: float = 0.0
    jpeg_quality: int = 0

    def __post_init__(self) -> None:
        check_finite("camera.tilt_rad", self.tilt_rad)
        check_nonnegative("camera.blur_sigma_px", self.blur_sigma_px)
        require(self.blur_sigma_px <= 5.0, "camera.blur_sigma_px must be <= 5")
        require(isinstance(self.jpeg_quality, int) and 0 <= self.jpeg_quality <= 100,
                "camera.jpeg_quality must be a whole number 0..100 (0: no compression)")
        require(abs(self.tilt_rad) < math.radians(60), "camera.tilt_rad must be within +-60 deg")
        for i, v in enumerate(self.offset_m):
            check_finite(f"camera.offset_m[{i}]", v)
        check_positive("camera.fps", self.fps)
        require(self.fps <= 240, "camera.fps must be <= 240")
        check_nonnegative("camera.latency_s", self.latency_s)
        check_nonnegative("camera.latency_jitter_s", self.latency_jitter_s)
        check_probability("camera.drop_prob", self.drop_prob)
        require(self.drop_prob < 1.0, "camera.drop_prob must be < 1 (no frame would ever arrive)")
        check_nonnegative("camera.noise_std_dn", self.noise_std_dn)
        check_positive("camera.exposure_time_s", self.exposure_time_s)
        require(self.exposure_time_s <= 1.0 / self.fps, "camera.exposure_time_s must be <= 1 / camera.fps")
        check_nonnegative("camera.gain_jitter_std", self.gain_jitter_std)
        check_positive("camera.auto_exposure_target_dn", self.auto_exposure_target_dn)
        check_positive("camera.auto_exposure_time_constant_s", self.auto_exposure_time_constant_s)


@dataclass(frozen=True)
class LightingConfig:
    """Room lights (``lights`` directional lights from above, no shadows) and ambient light.

    ``seed`` jitters the light directions, intensities and colour temperature; ``brightness`` scales all
    lights; ``ambient`` is the global ambient level; ``box_interior`` scales the brightness of the box's
    inside surfaces (the inside of a closed box is dim: with shadows off, this is how it stays dim; see
    ``sitl.world``); ``room_albedo`` scales the brightness of the room's own surfaces (walls, floor,
    ceiling and the posters on them; the box and its stand keep theirs): below about ``box_interior``
    x 0.6, a dark room around a lit box, whose exit, seen from inside, shows a room darker than the box's
    inside (its lit floor a horizon across the opening).
    """

    seed: int = 1
    brightness: float = 1.0
    ambient: float = 0.3
    box_interior: float = 0.6
    lights: int = 4
    room_albedo: float = 1.0

    def __post_init__(self) -> None:
        check_seed("lighting.seed", self.seed)
        check_positive("lighting.brightness", self.brightness)
        require(self.brightness <= 3.0, "lighting.brightness must be <= 3")
        check_nonnegative("lighting.ambient", self.ambient)
        require(self.ambient <= 1.0, "lighting.ambient must be <= 1")
        check_positive("lighting.box_interior", self.box_interior)
        require(self.box_interior <= 1.0, "lighting.box_interior must be <= 1")
        check_positive("lighting.room_albedo", self.room_albedo)
        require(self.room_albedo <= 1.0, "lighting.room_albedo must be <= 1")
        require(isinstance(self.lights, int) and 1 <= self.lights <= 7, "lighting.lights must be 1..7")


@dataclass(frozen=True)
class TextureConfig:
    """Procedural textures (``sitl.textures``): ``seed`` picks them; ``distractors`` posters/rectangles on the
    room walls; ``print_density`` scales the printed marks on the box (inside and outside); ``interior``
    ``"printed"`` (cardboard with dense printed marks) or ``"plain"`` (soft blotches and a few flat shapes);
    ``decoys``: dark rectangles of the entrance's aspect on the room walls (prints, shelves, frames)."""

    seed: int = 1
    distractors: int = 4
    print_density: float = 1.0
    interior: str = "printed"
    decoys: int = 0

    def __post_init__(self) -> None:
        check_seed("textures.seed", self.seed)
        require(isinstance(self.distractors, int) and 0 <= self.distractors <= 16,
             "textures.distractors must be 0..16")
        check_nonnegative("textures.print_density", self.print_density)
        require(self.print_density <= 3.0, "textures.print_density must be <= 3")
        require(self.interior in ("printed", "plain"), "textures.interior must be 'printed' or 'plain'")
        require(isinstance(self.decoys, int) and 0 <= self.decoys <= 8, "textures.decoys must be 0..8")


@dataclass(frozen=True)
class WindConfig:
    """Air motion: a mean wind (world NED) plus gusts (Ornstein-Uhlenbeck, per axis; vertical at 30 %)."""

    mean_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust_std_m_s: float = 0.05
    gust_time_constant_s: float = 2.0

    def __post_init__(self) -> None:
        for i, v in enumerate(self.mean_ned_m_s):
            check_finite(f"wind.mean_ned_m_s[{i}]", v)
        check_nonnegative("wind.gust_std_m_s", self.gust_std_m_s)
        check_positive("wind.gust_time_constant_s", self.gust_time_constant_s)


@dataclass(frozen=True)
class AeroConfig:
    """Proximity aerodynamics (``sitl.aero``), each with its own switch; magnitudes are documented there.

    * ``ground_effect``: Cheeseman-Bennett thrust ratio 1 / (1 - (R / 4h)^2) (h = prop height).
    * ``ceiling_effect``: 0.5 + 0.5 sqrt(1 + R^2 / (8 h^2)), clamped at 1.37.
    * ``wall_effect``: suction toward each wall, ``wall_force_ratio`` of the thrust at 1.5 R rotor-to-wall
      distance, growing like d^-``wall_exponent`` and fading to 0 at ``wall_cutoff_radii`` R, plus the
      vertex (two walls + floor) thrust loss to ``vertex_thrust_ratio``.
    * ``box_turbulence``: random recirculation force inside the box (std ``turbulence_force_ratio`` of the
      weight, 1 %, correlation time ``turbulence_time_constant_s``): a hovering vehicle wanders by 1-3 cm.
    """

    ground_effect: bool = True
    ceiling_effect: bool = True
    wall_effect: bool = True
    box_turbulence: bool = True
    wall_force_ratio: float = 0.02
    wall_exponent: float = 3.0
    wall_cutoff_radii: float = 3.0
    vertex_thrust_ratio: float = 0.93
    turbulence_force_ratio: float = 0.01
    turbulence_time_constant_s: float = 0.3

    def __post_init__(self) -> None:
        check_nonnegative("aero.wall_force_ratio", self.wall_force_ratio)
        require(self.wall_force_ratio <= 0.2, "aero.wall_force_ratio must be <= 0.2")
        check_positive("aero.wall_exponent", self.wall_exponent)
        check_finite("aero.wall_cutoff_radii", self.wall_cutoff_radii)
        require(self.wall_cutoff_radii > 1.5, "aero.wall_cutoff_radii must be > 1.5")
        check_positive("aero.vertex_thrust_ratio", self.vertex_thrust_ratio)
        require(0.5 <= self.vertex_thrust_ratio <= 1.0, "aero.vertex_thrust_ratio must be in [0.5, 1]")
        check_nonnegative("aero.turbulence_force_ratio", self.turbulence_force_ratio)
        check_positive("aero.turbulence_time_constant_s", self.turbulence_time_constant_s)


@dataclass(frozen=True)
class OdometryConfig:
    """How the vehicle's own odometry (visual-inertial / optical-flow like) drifts from the truth.

    The estimate integrates the true velocity with: a fixed scale error drawn from N(0, scale_error_std),
    a horizontal velocity bias that starts from N(0, velocity_bias_std_m_s) and random-walks with
    ``velocity_bias_walk_m_s_per_sqrt_s``, the same for the vertical axis with the ``vertical_`` values, and a
    yaw error that grows at a fixed rate drawn from N(0, yaw_drift_rate_std_rad_s) plus a random walk.
    ``enabled = false`` makes odometry perfect.  ``height_noise_std_m`` is the downward range sensor's noise.
    ``yaw_scale_error`` is a fixed gyro scale error: the odometry reads a true turn of a as a (1 + error),
    so a half turn flown on odometry is pi / (1 + error) in truth.
    """

    enabled: bool = True
    scale_error_std: float = 0.02
    velocity_bias_std_m_s: float = 0.003
    velocity_bias_walk_m_s_per_sqrt_s: float = 0.001
    vertical_bias_std_m_s: float = 0.002
    vertical_bias_walk_m_s_per_sqrt_s: float = 0.001
    yaw_drift_rate_std_rad_s: float = math.radians(0.05)
    yaw_walk_rad_per_sqrt_s: float = math.radians(0.05)
    height_noise_std_m: float = 0.003
    yaw_scale_error: float = 0.0

    def __post_init__(self) -> None:
        check_finite("odometry.yaw_scale_error", self.yaw_scale_error)
        require(abs(self.yaw_scale_error) <= 0.2, "odometry.yaw_scale_error must be within +-0.2")
        for f in dataclasses.fields(self):
            if f.name not in ("enabled", "yaw_scale_error"):
                check_nonnegative(f"odometry.{f.name}", getattr(self, f.name))
        require(self.scale_error_std <= 0.2, "odometry.scale_error_std must be <= 0.2")


@dataclass(frozen=True)
class PhysicsConfig:
    """MuJoCo timestep and the inner loop's rate (every ``control_decimation`` physics steps)."""

    timestep_s: float = 0.002
    control_decimation: int = 2

    def __post_init__(self) -> None:
        check_positive("physics.timestep_s", self.timestep_s)
        require(self.timestep_s <= 1.0 / 200.0, "physics.timestep_s must be <= 0.005 (physics >= 200 Hz)")
        require(isinstance(self.control_decimation, int) and 1 <= self.control_decimation <= 10,
             "physics.control_decimation must be 1..10")

    @property
    def rate_hz(self) -> float:
        return 1.0 / self.timestep_s

    @property
    def control_dt_s(self) -> float:
        return self.timestep_s * self.control_decimation


@dataclass(frozen=True)
class Scenario:
    """One simulated flight, reproducible from its TOML file alone (see the module docstring)."""

    name: str = "default"
    seed: int = 0
    time_limit_s: float = 180.0
    start: StartPose = field(default_factory=StartPose)
    box: BoxPlacement = field(default_factory=BoxPlacement)
    window: Window = field(default_factory=Window)
    room: RoomConfig = field(default_factory=RoomConfig)
    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    lighting: LightingConfig = field(default_factory=LightingConfig)
    textures: TextureConfig = field(default_factory=TextureConfig)
    wind: WindConfig = field(default_factory=WindConfig)
    aero: AeroConfig = field(default_factory=AeroConfig)
    odometry: OdometryConfig = field(default_factory=OdometryConfig)
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)

    def __post_init__(self) -> None:
        require(isinstance(self.name, str) and self.name != "", "name must be a non-empty string")
        check_seed("seed", self.seed)
        check_positive("time_limit_s", self.time_limit_s)
        r, b, w = self.room, self.box, self.window
        require(w.width_m < b.width_m - 2 * b.wall_thickness_m and w.height_m < b.height_m - 2 * b.wall_thickness_m,
                f"the window ({w.width_m} x {w.height_m} m) must be smaller than the box's front face "
                f"({b.width_m} x {b.height_m} m, walls {b.wall_thickness_m} m)")
        x, y, z = self.start.position_ned_m
        margin = self.vehicle.airframe.radius_m
        require(r.x_min_m + margin < x < r.x_max_m - margin and abs(y) < r.half_width_m - margin,
             f"start.position_ned_m {self.start.position_ned_m} must lie inside the room")
        require(self.start.height_m < r.height_m - self.vehicle.airframe.height_m,
             f"the take-off height ({self.start.height_m} m) must be below the ceiling ({r.height_m} m)")
        # the box's footprint (rotated) must fit in the room
        c, s = math.cos(b.yaw_rad), math.sin(b.yaw_rad)
        for dx in (0.0, b.depth_m):
            for dy in (-b.width_m / 2, b.width_m / 2):
                px, py = b.front_x_m + c * dx - s * dy, b.center_y_m + s * dx + c * dy
                require(r.x_min_m < px < r.x_max_m and abs(py) < r.half_width_m,
                     "the box must stand inside the room (check box.front_x_m, box.center_y_m, room)")
        require(b.entrance_height_m + b.height_m / 2 < r.height_m,
             "the box must fit under the ceiling (box.entrance_height_m, room.height_m)")
        # the start must not be inside the box or its stand
        bx = c * (x - b.front_x_m) + s * (y - b.center_y_m)
        by = -s * (x - b.front_x_m) + c * (y - b.center_y_m)
        require(not (-margin < bx < b.depth_m + margin and abs(by) < b.width_m / 2 + margin),
             f"start.position_ned_m {self.start.position_ned_m} is on or in the box's footprint")

    # -- conversions -----------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return to_dict(self)

    @staticmethod
    def from_dict(data: Mapping[str, Any]) -> "Scenario":
        return from_dict(Scenario, upgrade(dict(data), "<dict>"))

    def replace(self, **changes: Any) -> "Scenario":
        """A copy with top-level fields replaced (``dataclasses.replace``)."""
        return dataclasses.replace(self, **changes)


def dumps(scenario: Scenario) -> str:
    """The scenario as TOML text (every value written, so the file alone reproduces the run)."""
    header = (f"# SITL scenario {scenario.name!r} (sitl.scenarios.Scenario); units: m, s, rad; world NED.\n")
    return header + dumps_toml(to_dict(scenario))


def loads(text: str, *, source: str = "<string>") -> Scenario:
    """A scenario from TOML text; keys left out keep their defaults, unknown keys raise ConfigError."""
    return _loads_toml(Scenario, text, source=source, upgrade=upgrade)


def save(scenario: Scenario, path: str | Path) -> Path:
    p = Path(path)
    p.write_text(dumps(scenario), encoding="utf-8")
    return p


def load(path: str | Path) -> Scenario:
    """Load a scenario file; keys left out keep their defaults, unknown keys raise ConfigError."""
    return _load_toml(Scenario, path, upgrade=upgrade)



def upgrade(data: dict[str, Any], source: str) -> dict[str, Any]:
    """Read the old layout (``[box.box]`` and ``[box.window]``) as the flat one (``[box]``, ``[window]``).

    Logs a warning naming ``source``: rewrite the file with ``save(load(path), path)``.
    """
    box = data.get("box")
    if not isinstance(box, Mapping) or not any(isinstance(box.get(k), Mapping) for k in ("box", "window")):
        return data
    box = dict(box)
    inner = box.pop("box", {})
    window = box.pop("window", None)
    if not isinstance(inner, Mapping):
        raise ConfigError(f"{source}: box.box must be a table (old layout) or left out")
    clash = sorted(set(inner) & set(box))
    if clash:
        raise ConfigError(f"{source}: {', '.join(clash)} given in both [box] and [box.box]; keep them in [box]")
    box.update(inner)
    data = dict(data, box=box)
    if window is not None:
        if "window" in data:
            raise ConfigError(f"{source}: both [box.window] (old layout) and [window]; keep [window]")
        data["window"] = window
    log.warning("%s has the old scenario layout ([box.box], [box.window]); read as [box] and [window]. "
                "Rewrite it with sitl.scenarios.save(sitl.scenarios.load(path), path).", source)
    return data
