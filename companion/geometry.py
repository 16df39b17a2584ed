"""Pinhole geometry: pixels to metres, depth from a known width, camera to body to level frame.

Frames (the README's "Frames and units"):

* camera (OpenCV): x right, y down, z forward along the optical axis;
* body FRD: x forward, y right, z down; with the camera looking straight ahead, body = (z_c, x_c, y_c);
* level: the body frame with roll and pitch taken out (yaw kept): x forward along the heading, y right,
  z down along gravity.  The paper's "UAV frame" for the errors Y_e, Z_e is this frame: a lateral or
  vertical velocity command acts in it.

Equations of the paper implemented here: Eq. 1 and 5 (:func:`pixel_to_camera`), Eq. 7
(:func:`depth_from_width`), Eq. 2, 3 and 6 (:func:`camera_to_level`).  The paper multiplies
R_C^U by (X_ec, Y_ec, 1); we rotate the full camera-frame point (X_ec, Y_ec, D), which is what the
rotation means geometrically and gives the same result when roll and pitch are zero.

:class:`CameraModel` (intrinsics, image size, distortion; :data:`PAPER_CAMERA` is the paper's K) and
:class:`CameraMount` (the camera's tilt and offset on the body) live here with the geometry they serve;
``companion.config`` re-exports them.  Angles are radians.  This module is a
leaf (numpy and ``companion.validators``): ``vehicles`` and ``sitl`` use it too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.errors import InvalidArgument
from companion.validators import check_positive, require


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
            raise InvalidArgument("points behind the camera (z <= 0) cannot be projected")
        u = self.fx * p[:, 0] / p[:, 2] + self.cx
        v = self.fy * p[:, 1] / p[:, 2] + self.cy
        return np.stack([u, v], axis=1)

    def scaled(self, width: int, height: int) -> "CameraModel":
        """The same camera at another resolution (intrinsics scaled with the image)."""
        sx, sy = width / self.width, height / self.height
        return CameraModel(self.fx * sx, self.fy * sy, self.cx * sx, self.cy * sy, width, height, self.dist)


#: The paper's calibrated Tello camera (Eq. 9) at 480 x 360.
PAPER_CAMERA = CameraModel()


#: Rotation taking camera-frame vectors to body-frame vectors for a camera looking straight ahead.
R_BODY_FROM_CAMERA = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def pixel_to_camera(u_px: float, v_px: float, depth_m: float, camera: CameraModel) -> np.ndarray:
    """Camera-frame point (x_c, y_c, z_c = depth) of the pixel (u, v) at depth ``depth_m`` (Eq. 1, 5).

    The offsets are taken from the principal point: x_c = D (u - c_x) / f_x, y_c = D (v - c_y) / f_y.
    """
    if not depth_m > 0:
        raise InvalidArgument(f"depth must be > 0 m, got {depth_m!r}")
    return np.array([depth_m * (u_px - camera.cx) / camera.fx,
                     depth_m * (v_px - camera.cy) / camera.fy,
                     depth_m])


def depth_from_width(width_px: float, width_m: float, fx: float) -> float:
    """Distance along the optical axis of an object of known width (Eq. 7): D = f_x W_r / W_i."""
    if not width_px > 0:
        raise InvalidArgument(f"apparent width must be > 0 px, got {width_px!r}")
    return fx * width_m / width_px


def skew_rad(yaw_error_px: float, depth_m: float, fy: float, width_m: float, height_m: float) -> float:
    """The angle between the optical axis and the entrance's normal that Eq. 8's ``yaw_error_px`` (right
    edge height minus left) means at ``depth_m``: the edges' heights f H / z differ by f H W sin(angle) /
    depth^2, the sides (``width_m`` W apart, ``height_m`` H tall) W sin(angle) apart in depth.  Signed as
    ``yaw_error_px``.  First order: within 6 % to 12 deg on Eq. 7's depth, larger angles read larger (20 deg
    as 23).  The same pixels are a small angle far away and a large one near (6 px, fy 467: 14 deg at
    1.6 m, 2.0 deg at 0.6 m)."""
    if not (depth_m > 0.0 and fy > 0.0 and width_m > 0.0 and height_m > 0.0):
        raise InvalidArgument(f"skew_rad: depth {depth_m!r} m, fy {fy!r} px and the entrance's size "
                              f"{width_m!r} x {height_m!r} m must be > 0")
    s = yaw_error_px * depth_m * depth_m / (fy * width_m * height_m)
    return math.asin(max(-1.0, min(1.0, s)))


def rot_x(angle_rad: float) -> np.ndarray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle_rad: float) -> np.ndarray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle_rad: float) -> np.ndarray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def body_from_camera(camera_tilt_rad: float = 0.0) -> np.ndarray:
    """R_B^C for a camera fixed to the body and pitched up by ``camera_tilt_rad`` (down if negative)."""
    return rot_y(camera_tilt_rad) @ R_BODY_FROM_CAMERA


@dataclass(frozen=True)
class CameraMount:
    """Where the camera sits on the body: pitched up by ``tilt_rad`` (down if negative) from body x, its
    optical centre at ``offset_frd_m`` (body FRD, metres) from the body origin (the point the autopilot's
    odometry and velocity commands refer to).  The default, level at the origin, is the paper's Tello.

    A camera 5 cm above the body origin that centres an entrance puts the vehicle 5 cm under it; a camera
    tilted down 5 deg sees an entrance at its own height 40 px above the principal point: both are
    errors of the alignment unless the mount is known.
    """

    tilt_rad: float = 0.0
    offset_frd_m: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        offset = tuple(float(v) for v in self.offset_frd_m)
        require(math.isfinite(self.tilt_rad) and abs(self.tilt_rad) < math.radians(60),
                f"camera_mount.tilt_rad must be finite and within +-60 deg (1.047 rad), got {self.tilt_rad!r}")
        require(len(offset) == 3 and all(math.isfinite(v) and abs(v) <= 1.0 for v in offset),
                f"camera_mount.offset_frd_m must be 3 finite body FRD metres within +-1 m, got {self.offset_frd_m!r}")
        object.__setattr__(self, "offset_frd_m", offset)

    @property
    def body_from_camera(self) -> np.ndarray:
        """R_B^C: camera-frame vectors to body FRD."""
        return body_from_camera(self.tilt_rad)

    def camera_to_body(self, point_cam: np.ndarray) -> np.ndarray:
        """A camera-frame point (metres) as a body FRD point (from the body origin)."""
        return self.body_from_camera @ np.asarray(point_cam, np.float64).reshape(3) + np.asarray(self.offset_frd_m)

    def camera_pose_ned(self, position_ned_m, roll_rad: float, pitch_rad: float,
                        yaw_rad: float) -> tuple[np.ndarray, np.ndarray]:
        """The camera's pose in world NED for a body pose: (R_ned_from_camera 3 x 3, position NED)."""
        r_nb = ned_from_body(roll_rad, pitch_rad, yaw_rad)
        pos = np.asarray(position_ned_m, np.float64).reshape(3) + r_nb @ np.asarray(self.offset_frd_m)
        return r_nb @ self.body_from_camera, pos

    def camera_to_ned(self, point_cam: np.ndarray, position_ned_m, roll_rad: float, pitch_rad: float,
                      yaw_rad: float) -> np.ndarray:
        """A camera-frame point (metres) in world NED for a body pose."""
        r_nc, pos = self.camera_pose_ned(position_ned_m, roll_rad, pitch_rad, yaw_rad)
        return pos + r_nc @ np.asarray(point_cam, np.float64).reshape(3)


#: A camera level at the body origin (the paper's Tello; the default everywhere).
LEVEL_MOUNT = CameraMount()


def level_from_body(roll_rad: float, pitch_rad: float) -> np.ndarray:
    """R(theta) R(phi) of Eq. 2: body FRD vectors to the level frame (ZYX Euler angles, yaw removed)."""
    return rot_y(pitch_rad) @ rot_x(roll_rad)


def ned_from_body(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """Body FRD vectors to world NED (ZYX Euler angles): the yaw on top of :func:`level_from_body`."""
    return rot_z(yaw_rad) @ level_from_body(roll_rad, pitch_rad)


def camera_to_level(point_cam: np.ndarray, roll_rad: float = 0.0, pitch_rad: float = 0.0,
                    camera_tilt_rad: float = 0.0) -> np.ndarray:
    """Rotate a camera-frame vector into the level frame with the vehicle's roll and pitch (Eq. 3, 6)."""
    r = level_from_body(roll_rad, pitch_rad) @ body_from_camera(camera_tilt_rad)
    return r @ np.asarray(point_cam, dtype=np.float64).reshape(3)


def camera_point_to_level(point_cam: np.ndarray, roll_rad: float, pitch_rad: float,
                          mount: CameraMount = LEVEL_MOUNT) -> np.ndarray:
    """A camera-frame point as a level-frame point from the body origin: the mount's tilt and offset,
    then the vehicle's roll and pitch."""
    r_lb = level_from_body(roll_rad, pitch_rad)
    return (r_lb @ mount.body_from_camera) @ np.asarray(point_cam, np.float64).reshape(3) + \
        r_lb @ np.asarray(mount.offset_frd_m)


@dataclass(frozen=True)
class LevelErrors:
    """Where the target is relative to the vehicle, in the level frame, metres.

    ``forward_m`` is X_e (along the heading), ``right_m`` is Y_e, ``down_m`` is Z_e; positive values mean
    the target is ahead, to the right and below.
    """

    forward_m: float
    right_m: float
    down_m: float


def target_errors(center_px: tuple[float, float], depth_m: float, camera: CameraModel,
                  roll_rad: float = 0.0, pitch_rad: float = 0.0, camera_tilt_rad: float = 0.0,
                  reference_px: tuple[float, float] | None = None,
                  mount: CameraMount | None = None) -> LevelErrors:
    """The paper's positional errors (Eq. 4-6) of a target seen at ``center_px`` at ``depth_m``.

    ``reference_px`` is the reference point (x_ri, y_ri) of Eq. 4; by default the principal point, so the
    errors are the target's offsets from the optical axis.  Roll and pitch rotate the camera-frame
    point into the level frame so that a tilted vehicle does not see a false lateral or vertical error.
    With a ``mount`` (which then replaces ``camera_tilt_rad``) the errors are measured from the body
    origin, not the camera: the vehicle, not its camera, is aligned with the target.
    """
    ref_u, ref_v = (camera.cx, camera.cy) if reference_px is None else reference_px
    u = center_px[0] - ref_u + camera.cx
    v = center_px[1] - ref_v + camera.cy
    if mount is not None:
        p = camera_point_to_level(pixel_to_camera(u, v, depth_m, camera), roll_rad, pitch_rad, mount)
    else:
        p = camera_to_level(pixel_to_camera(u, v, depth_m, camera), roll_rad, pitch_rad, camera_tilt_rad)
    return LevelErrors(forward_m=float(p[0]), right_m=float(p[1]), down_m=float(p[2]))


def wrap_angle(angle_rad: float) -> float:
    """The angle in [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi
