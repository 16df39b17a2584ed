"""Configuration values: camera, entrance, box, thresholds, gains and the mission settings.

All values are frozen dataclasses in SI units (metres, seconds, radians); pixel quantities say ``_px``.
The defaults are the numbers of the paper (Kumar et al., section IV):

* camera K = [[466, 0, 247], [0, 467, 174], [0, 0, 1]] at 480 x 360 (Eq. 9),
* box 75 x 75 x 120 cm (width x height x depth along the flight axis), entrance 48 x 28 cm,
* thresholds D_t1 = 1.55 m, D_t2 = 1.65 m, D_t3 = 0.70 m, D_t4 = 0.95 m, Y_t = Z_t = 0.015 m,
  psi_t = 6 px,
* PID gains k_py = 68, k_iy = 0.73, k_dy = 4.9, k_pz = 106, k_iz = 0.5, k_dz = 6.1, k_ppsi = 0.8,
  k_ipsi = 8e-4, k_dpsi = 5e-3, tuned in Tello rc units (-100..100) per metre (per pixel for yaw).

The rc gains are converted to SI once, here, with :data:`TELLO_RC_FULL_SCALE_M_S` and
:data:`TELLO_RC_FULL_SCALE_RAD_S` (see :meth:`Gains.from_tello_rc`).

This module is a leaf (numpy and the standard library only), shared by ``companion``, ``vehicles``
and ``sitl``.  :func:`load_config` reads a TOML file into a :class:`MissionConfig`, rejecting unknown
keys, wrong types and impossible values with a :class:`~companion.errors.ConfigError` that names the key.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, TypeVar

import numpy as np

from companion.errors import ConfigError

#: Forward/lateral/vertical speed, in m/s, that a Tello reaches at rc stick value 100.  The SDK gives no
#: unit for rc values (they are stick percentages); 1.0 m/s at full stick is the Tello's "slow" SDK mode
#: as measured by hobbyists and is the value the paper's gains are converted with.
TELLO_RC_FULL_SCALE_M_S = 1.0
#: Yaw rate, in rad/s, at rc stick value 100 (about 100 deg/s; same caveat as above).
TELLO_RC_FULL_SCALE_RAD_S = math.radians(100.0)


# Validators shared by every config dataclass of the project (sitl.scenarios uses them too).
def require(cond: bool, message: str) -> None:
    """Raise :class:`ConfigError` with ``message`` unless ``cond``."""
    if not cond:
        raise ConfigError(message)


def check_finite(name: str, value: float) -> None:
    require(isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value),
            f"{name} must be a finite number, got {value!r}")


def check_nonnegative(name: str, value: float) -> None:
    check_finite(name, value)
    require(value >= 0, f"{name} must be >= 0, got {value!r}")


def check_positive(name: str, value: float) -> None:
    check_finite(name, value)
    require(value > 0, f"{name} must be > 0, got {value!r}")


@dataclass(frozen=True)
class CameraModel:
    """Pinhole camera: focal lengths and principal point in pixels, image size, OpenCV distortion.

    Camera frame (OpenCV): x right, y down, z forward along the optical axis.
    """

    fx: float = 466.0
    fy: float = 467.0
    cx: float = 247.0
    cy: float = 174.0
    width: int = 480
    height: int = 360
    dist: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        for name in ("fx", "fy"):
            check_positive(f"camera.{name}", getattr(self, name))
        for name in ("width", "height"):
            value = getattr(self, name)
            require(
                isinstance(value, int) and not isinstance(value, bool) and 8 <= value <= 10000,
                f"camera.{name} must be a whole number of pixels in 8..10000, got {value!r}",
            )
        require(
            0 <= self.cx <= self.width and 0 <= self.cy <= self.height,
            f"camera principal point ({self.cx}, {self.cy}) must lie inside the "
            f"{self.width} x {self.height} image",
        )
        dist = tuple(float(d) for d in self.dist)
        require(
            len(dist) in (0, 4, 5, 8, 12, 14) and all(math.isfinite(d) for d in dist),
            f"camera.dist must hold 0, 4, 5, 8, 12 or 14 finite OpenCV coefficients, got {self.dist!r}",
        )
        object.__setattr__(self, "dist", dist)

    @property
    def K(self) -> np.ndarray:
        """The 3 x 3 intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def dist_coeffs(self) -> np.ndarray:
        """Distortion coefficients as OpenCV wants them (zeros when there are none)."""
        return np.array(self.dist if self.dist else (0.0, 0.0, 0.0, 0.0), dtype=np.float64)

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) in pixels."""
        return (self.width, self.height)

    @property
    def hfov_rad(self) -> float:
        return 2.0 * math.atan2(self.width / 2.0, self.fx)

    @property
    def vfov_rad(self) -> float:
        return 2.0 * math.atan2(self.height / 2.0, self.fy)

    def project(self, points_cam: np.ndarray) -> np.ndarray:
        """Project N x 3 camera-frame points (metres, z > 0) to N x 2 pixels (no distortion)."""
        p = np.asarray(points_cam, dtype=np.float64).reshape(-1, 3)
        if np.any(p[:, 2] <= 0):
            raise ValueError("points behind the camera (z <= 0) cannot be projected")
        u = self.fx * p[:, 0] / p[:, 2] + self.cx
        v = self.fy * p[:, 1] / p[:, 2] + self.cy
        return np.stack([u, v], axis=1)

    def scaled(self, width: int, height: int) -> "CameraModel":
        """The same camera at another resolution (intrinsics scaled with the image)."""
        sx, sy = width / self.width, height / self.height
        return CameraModel(self.fx * sx, self.fy * sy, self.cx * sx, self.cy * sy, width, height, self.dist)


#: The paper's calibrated Tello camera (Eq. 9) at 480 x 360.
PAPER_CAMERA = CameraModel()


@dataclass(frozen=True)
class Window:
    """The entrance: a rectangular opening of known size in a planar wall."""

    width_m: float = 0.48
    height_m: float = 0.28

    def __post_init__(self) -> None:
        check_positive("window.width_m", self.width_m)
        check_positive("window.height_m", self.height_m)
        require(self.width_m <= 20 and self.height_m <= 20, "window sizes are metres: at most 20 m")

    @property
    def aspect(self) -> float:
        """width / height."""
        return self.width_m / self.height_m

    def corners_m(self) -> np.ndarray:
        """Corners TL, TR, BR, BL in the window's own plane frame: x right, y down, origin at the centre."""
        w, h = self.width_m / 2.0, self.height_m / 2.0
        return np.array([[-w, -h], [w, -h], [w, h], [-w, h]], dtype=np.float64)


@dataclass(frozen=True)
class Box:
    """The constrained space: a closed box with the entrance centred on its front face.

    ``depth_m`` runs along the flight axis (from the entrance face to the back wall), ``width_m`` across
    it and ``height_m`` up.  The paper's box is 75 x 75 x 120 cm.
    """

    width_m: float = 0.75
    height_m: float = 0.75
    depth_m: float = 1.20
    wall_thickness_m: float = 0.01

    def __post_init__(self) -> None:
        for name in ("width_m", "height_m", "depth_m", "wall_thickness_m"):
            check_positive(f"box.{name}", getattr(self, name))
        require(self.wall_thickness_m < min(self.width_m, self.height_m, self.depth_m) / 4,
                 "box.wall_thickness_m must be much smaller than the box")


@dataclass(frozen=True)
class Airframe:
    """The airframe's size, for clearances: footprint side and height (paper: 17 x 17 cm with guards)."""

    size_m: float = 0.17
    height_m: float = 0.05

    def __post_init__(self) -> None:
        check_positive("airframe.size_m", self.size_m)
        check_positive("airframe.height_m", self.height_m)

    @property
    def radius_m(self) -> float:
        """Half the footprint diagonal: the radius the airframe sweeps while it turns."""
        return self.size_m / math.sqrt(2.0)


@dataclass(frozen=True)
class Thresholds:
    """The paper's alignment thresholds (Eq. 10 for Part 1 and Eq. 15 for Part 2)."""

    d_t1_m: float = 1.55
    d_t2_m: float = 1.65
    d_t3_m: float = 0.70
    d_t4_m: float = 0.95
    y_t_m: float = 0.015
    z_t_m: float = 0.015
    psi_t_px: float = 6.0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            check_positive(f"thresholds.{f.name}", getattr(self, f.name))
        require(self.d_t1_m < self.d_t2_m, "thresholds: d_t1_m must be smaller than d_t2_m")
        require(self.d_t3_m < self.d_t4_m, "thresholds: d_t3_m must be smaller than d_t4_m")

    @property
    def enter_depth_m(self) -> float:
        """Middle of the Part 1 alignment band (D_t1, D_t2)."""
        return 0.5 * (self.d_t1_m + self.d_t2_m)

    @property
    def exit_depth_m(self) -> float:
        """Middle of the Part 2 alignment band (D_t3, D_t4)."""
        return 0.5 * (self.d_t3_m + self.d_t4_m)


@dataclass(frozen=True)
class PidGains:
    """PID gains in SI: output unit per error unit (and per error unit-second, and per unit/s)."""

    kp: float
    ki: float = 0.0
    kd: float = 0.0

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd"):
            check_nonnegative(f"PID gain {name}", getattr(self, name))


@dataclass(frozen=True)
class Gains:
    """The three PIDs: lateral (Y, m/s per m), vertical (Z, m/s per m), yaw (rad/s per pixel)."""

    y: PidGains = field(default_factory=lambda: Gains.paper().y)
    z: PidGains = field(default_factory=lambda: Gains.paper().z)
    yaw: PidGains = field(default_factory=lambda: Gains.paper().yaw)

    @staticmethod
    def from_tello_rc(y: tuple[float, float, float], z: tuple[float, float, float],
                      yaw: tuple[float, float, float]) -> "Gains":
        """Convert gains tuned in Tello rc units (-100..100) per metre, or per pixel for yaw, to SI.

        An rc value r commands ``r / 100 * TELLO_RC_FULL_SCALE_M_S`` m/s (or ``... _RAD_S`` rad/s), so
        every gain is multiplied by ``full_scale / 100``.
        """
        lin = TELLO_RC_FULL_SCALE_M_S / 100.0
        ang = TELLO_RC_FULL_SCALE_RAD_S / 100.0
        return Gains(
            y=PidGains(*(g * lin for g in y)),
            z=PidGains(*(g * lin for g in z)),
            yaw=PidGains(*(g * ang for g in yaw)),
        )

    @staticmethod
    def paper() -> "Gains":
        """The paper's gains: Y (68, 0.73, 4.9), Z (106, 0.5, 6.1), yaw (0.8, 8e-4, 5e-3), rc units."""
        return Gains.from_tello_rc(y=(68.0, 0.73, 4.9), z=(106.0, 0.5, 6.1), yaw=(0.8, 8e-4, 5e-3))


@dataclass(frozen=True)
class Limits:
    """Speed limits of the commands the controller sends, and the constant forward speed C (Eq. 11)."""

    forward_speed_m_s: float = 0.4
    max_lateral_m_s: float = 0.4
    max_vertical_m_s: float = 0.4
    max_yaw_rate_rad_s: float = math.radians(40.0)
    move_speed_m_s: float = 0.4

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            check_positive(f"limits.{f.name}", getattr(self, f.name))
        require(self.forward_speed_m_s <= 2.0 and self.move_speed_m_s <= 2.0,
                 "limits: forward and move speeds above 2 m/s are not safe inside a box")


@dataclass(frozen=True)
class Timeouts:
    """Per-phase time limits and the failsafe timings, in seconds."""

    takeoff_s: float = 10.0
    search_s: float = 30.0
    align_s: float = 60.0
    enter_s: float = 20.0
    turn_s: float = 15.0
    align_exit_s: float = 45.0
    exit_s: float = 20.0
    lost_hold_after_s: float = 0.5
    lost_abort_after_s: float = 5.0
    mission_s: float = 180.0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            check_positive(f"timeouts.{f.name}", getattr(self, f.name))
        require(self.lost_hold_after_s < self.lost_abort_after_s,
                 "timeouts: lost_hold_after_s must be smaller than lost_abort_after_s")


@dataclass(frozen=True)
class MissionConfig:
    """Everything the mission needs: geometry of camera, entrance, box and airframe, thresholds, gains."""

    camera: CameraModel = field(default_factory=CameraModel)
    window: Window = field(default_factory=Window)
    box: Box = field(default_factory=Box)
    airframe: Airframe = field(default_factory=Airframe)
    thresholds: Thresholds = field(default_factory=Thresholds)
    gains: Gains = field(default_factory=Gains)
    limits: Limits = field(default_factory=Limits)
    timeouts: Timeouts = field(default_factory=Timeouts)
    end_action: str = "land"

    def __post_init__(self) -> None:
        require(self.end_action in ("land", "hold"),
                 f"end_action must be 'land' or 'hold', got {self.end_action!r}")
        require(self.window.width_m < self.box.width_m and self.window.height_m < self.box.height_m,
                 "the window must be smaller than the box face it is cut into")
        require(self.airframe.size_m < self.window.width_m,
                 "the airframe is wider than the entrance: it cannot pass")
        require(self.thresholds.d_t4_m + self.airframe.radius_m < self.box.depth_m,
                 "thresholds.d_t4_m plus the airframe radius must fit inside box.depth_m "
                 "(the exit alignment happens inside the box)")


# --------------------------------------------------------------------------------------------------
# Loading from plain data (TOML)

T = TypeVar("T")


def _convert(tp: Any, value: Any, key: str) -> Any:
    """Convert a TOML value to the annotated type ``tp`` or raise a ConfigError naming ``key``."""
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        if not isinstance(value, Mapping):
            raise ConfigError(f"{key} must be a table, got {type(value).__name__}")
        return from_dict(tp, value, prefix=key)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None:
            return None
        return _convert(args[0], value, key)
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{key} must be an array, got {type(value).__name__}")
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, f"{key}[{i}]") for i, v in enumerate(value))
        if len(args) != len(value):
            raise ConfigError(f"{key} must have {len(args)} elements, got {len(value)}")
        return tuple(_convert(a, v, f"{key}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key} must be a number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key} must be a whole number, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key} must be true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key} must be a string, got {value!r}")
        return value
    raise ConfigError(f"{key}: unsupported config type {tp!r}")  # pragma: no cover - programming error


def from_dict(cls: type[T], data: Mapping[str, Any], prefix: str = "") -> T:
    """Build the frozen dataclass ``cls`` from plain data, with the dataclass's defaults for missing keys.

    Unknown keys, wrong types and values the dataclass rejects raise :class:`ConfigError` naming the key.
    """
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(data) - set(fields))
    where = f"[{prefix}]" if prefix else "the top level"
    if unknown:
        raise ConfigError(f"unknown key(s) {', '.join(unknown)} in {where}; "
                          f"known keys: {', '.join(sorted(fields))}")
    kwargs = {}
    for name, value in data.items():
        key = f"{prefix}.{name}" if prefix else name
        kwargs[name] = _convert(hints[name], value, key)
    try:
        return cls(**kwargs)
    except ConfigError as exc:
        raise ConfigError(f"in {where}: {exc}") from None
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"in {where}: {exc}") from None


def to_dict(obj: Any) -> dict[str, Any]:
    """Plain data (TOML/JSON-ready) from a config dataclass; the inverse of :func:`from_dict`."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            out[f.name] = to_dict(value)
        elif isinstance(value, tuple):
            out[f.name] = list(value)
        else:
            out[f.name] = value
    return out


def read_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file, turning a missing file or a syntax error into a ConfigError."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"config file {p} does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p} is not valid TOML: {exc}") from None


def load_config(path: str | Path) -> MissionConfig:
    """Load a :class:`MissionConfig` from a TOML file; keys left out keep the paper's defaults."""
    data = read_toml(path)
    try:
        return from_dict(MissionConfig, data)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def dumps_toml(data: Mapping[str, Any]) -> str:
    """Write plain data (nested dicts of numbers, strings, bools and arrays) as TOML text."""
    lines: list[str] = []

    def scalar(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (int, float)):
            return repr(v)
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(scalar(x) for x in v) + "]"
        raise TypeError(f"cannot write {type(v).__name__} to TOML")

    def table(prefix: str, d: Mapping[str, Any]) -> None:
        plain = {k: v for k, v in d.items() if not isinstance(v, Mapping) and v is not None}
        nested = {k: v for k, v in d.items() if isinstance(v, Mapping)}
        if prefix and (plain or not nested):
            lines.append(f"[{prefix}]")
        for k, v in plain.items():
            lines.append(f"{k} = {scalar(v)}")
        if plain:
            lines.append("")
        for k, v in nested.items():
            table(f"{prefix}.{k}" if prefix else k, v)

    table("", data)
    return "\n".join(lines).rstrip() + "\n"
