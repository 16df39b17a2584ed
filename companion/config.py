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

:func:`load_config` reads a TOML file into a :class:`MissionConfig` (with ``companion.tomlio``), rejecting
unknown keys, wrong types and impossible values with a :class:`~companion.errors.ConfigError` that names
the key.  ``CameraModel``, ``CameraMount`` and ``PAPER_CAMERA`` live in ``companion.geometry``, the
validators in ``companion.validators`` and the TOML engine in ``companion.tomlio``; all are importable
from here too.
A leaf (with those three), shared by ``companion``, ``vehicles`` and ``sitl``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from companion.geometry import PAPER_CAMERA, CameraModel, CameraMount
from companion.tomlio import dumps_toml, from_dict, read_toml, to_dict
from companion.tomlio import load as _load_toml
from companion.validators import check_finite, check_nonnegative, check_positive, require

__all__ = [
    "PAPER_CAMERA", "TELLO_RC_FULL_SCALE_M_S", "TELLO_RC_FULL_SCALE_RAD_S",
    "Airframe", "Box", "CameraModel", "CameraMount", "Gains", "Limits", "MissionConfig", "PidGains",
    "Thresholds", "Timeouts", "Window",
    "check_finite", "check_nonnegative", "check_positive", "dumps_toml", "from_dict", "load_config",
    "read_toml", "require", "to_dict",
]

#: Forward/lateral/vertical speed, in m/s, that a Tello reaches at rc stick value 100.  The SDK gives no
#: unit for rc values (they are stick percentages); 1.0 m/s at full stick is the Tello's "slow" SDK mode
#: as measured by hobbyists and is the value the paper's gains are converted with.
TELLO_RC_FULL_SCALE_M_S = 1.0
#: Yaw rate, in rad/s, at rc stick value 100 (about 100 deg/s; same caveat as above).
TELLO_RC_FULL_SCALE_RAD_S = math.radians(100.0)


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

    def face_corners_m(self) -> np.ndarray:
        """The front face's corners TL, TR, BR, BL in the entrance's plane frame (x right, y down, origin at
        the entrance centre, which is centred on the face), 4 x 2."""
        w, h = self.width_m / 2.0, self.height_m / 2.0
        return np.array([[-w, -h], [w, -h], [w, h], [-w, h]], dtype=np.float64)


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

    forward_speed_m_s: float = 0.5
    max_lateral_m_s: float = 0.4
    max_vertical_m_s: float = 0.4
    max_yaw_rate_rad_s: float = math.radians(40.0)
    move_speed_m_s: float = 0.5

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            check_positive(f"limits.{f.name}", getattr(self, f.name))
        require(self.forward_speed_m_s <= 2.0 and self.move_speed_m_s <= 2.0,
                 "limits: forward and move speeds above 2 m/s are not safe inside a box")


@dataclass(frozen=True)
class Timeouts:
    """Per-phase time limits and the failsafe timings, in seconds."""

    takeoff_s: float = 10.0
    #: the search's plan reaches its last height step, 0.6 m below the start, at about 37 s (30 s cut it off);
    #: a search still flying its height steps is not cut off (a slower vehicle takes longer over them:
    #: 44 s in rig-21-2), ``outside_s`` bounds it
    search_s: float = 45.0
    align_s: float = 60.0
    enter_s: float = 20.0
    turn_s: float = 15.0
    align_exit_s: float = 45.0
    exit_s: float = 20.0
    #: the way out along the entry line when the exit is not seen (a square-up turn and the move out)
    retrace_s: float = 30.0
    lost_hold_after_s: float = 0.5
    lost_abort_after_s: float = 5.0
    mission_s: float = 180.0
    #: SEARCH and ALIGN together, back-offs and re-acquisitions included (each restarts its phase's
    #: timer): an entrance not reached in this time outside is given up on
    outside_s: float = 75.0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            check_positive(f"timeouts.{f.name}", getattr(self, f.name))
        require(self.lost_hold_after_s < self.lost_abort_after_s,
                 "timeouts: lost_hold_after_s must be smaller than lost_abort_after_s")


@dataclass(frozen=True)
class MissionConfig:
    """Everything the mission needs: geometry of camera, entrance, box and airframe, thresholds, gains."""

    camera: CameraModel = field(default_factory=CameraModel)
    #: where the camera sits on the body (tilt, offset): the errors are the body origin's, not the camera's
    camera_mount: CameraMount = field(default_factory=CameraMount)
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


#: Tables of the one config file that are not the mission's: the vehicle and the outputs, read by
#: :mod:`companion.settings` (``load_config`` skips them, so one file serves both).
NON_MISSION_TABLES = ("vehicle", "output")


def _mission_tables(data: dict, source: str) -> dict:
    return {k: v for k, v in data.items() if k not in NON_MISSION_TABLES}


def load_config(path: str | Path) -> MissionConfig:
    """Load a :class:`MissionConfig` from a TOML file; keys left out keep the paper's defaults.

    The file may also hold the ``[vehicle]`` and ``[output]`` tables of :mod:`companion.settings`.
    """
    return _load_toml(MissionConfig, path, upgrade=_mission_tables)
