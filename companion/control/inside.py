"""What the controller knows and does inside the box: the odometry's height fixed by the range sensor,
holding on the entry line, and how far the odometry may have drifted since the entrance was last seen.

Inside the box the downward range sensor sees the box's floor, ``box.height_m / 2 - wall_thickness_m``
below the entrance centre (the entrance is centred on the front face, :class:`companion.config.Box`): the
vehicle's true height against the opening, where the odometry has drifted by its vertical bias since the
entrance was last seen (1 cm/s in the hard worlds: 15 cm after a blind move, a turn and a search, more
than the opening's 11.5 cm of vertical clearance).  :class:`FloorHeightFix` keeps the difference as a
correction of the odometry's down coordinate.  Pure, time passed in.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, replace

from companion.config import Airframe, Box, CameraModel, Thresholds, Window
from companion.geometry import CameraMount
from companion.control.decisions import ControllerSettings
from companion.control.entry import EntryPath, toward
from vehicles.base import BodyVelocity, Telemetry

log = logging.getLogger(__name__)


@dataclass
class FloorHeightFix:
    """The correction (m, added to the odometry's down coordinate) the box's floor gives, and when."""

    dz_m: float = 0.0
    fixed_s: float | None = None

    def corrected(self, tel: Telemetry) -> Telemetry:
        if self.dz_m == 0.0:
            return tel
        x, y, z = tel.position_ned_m
        return replace(tel, position_ned_m=(x, y, z + self.dz_m))

    def update(self, tel: Telemetry, entry: EntryPath, box: Box, s: ControllerSettings) -> None:
        """One range reading inside the box.  Only readings over the floor (past the front wall, short of
        the back wall) and within ``range_fix_max_m`` of what the odometry expects count (anything else is
        not the floor: an open box, the stand, the ground)."""
        if not s.range_fix_inside or tel.height_m is None or entry.centre is None or entry.axis_rad is None:
            return
        x, y, z = tel.position_ned_m
        along, _, _ = entry.along_and_off((x, y, z + self.dz_m))
        margin = box.wall_thickness_m + s.range_fix_wall_margin_m
        if not margin < along < box.depth_m - margin:
            return
        below_centre = (0.5 * box.height_m - box.wall_thickness_m) - tel.height_m  # true, down positive
        dz = below_centre - (z - entry.centre[2])
        if abs(dz) > s.range_fix_max_m:
            return
        if self.fixed_s is None:
            log.info("range sensor inside the box: the odometry's height is %+.1f cm off", dz * 100)
            self.dz_m = dz
        else:
            self.dz_m += s.range_fix_gain * (dz - self.dz_m)
        self.fixed_s = tel.time_s


def to_axis(forward_m: float, right_m: float, yaw_rad: float, axis_rad: float) -> tuple[float, float]:
    """A level-frame offset (forward, right) seen at heading ``yaw_rad``, as (along, across) the heading
    ``axis_rad`` (the exit axis: errors measured across it do not change as the vehicle yaws)."""
    d = yaw_rad - axis_rad
    c, s = math.cos(d), math.sin(d)
    return forward_m * c - right_m * s, forward_m * s + right_m * c


def from_axis(along_m: float, across_m: float, yaw_rad: float, axis_rad: float) -> tuple[float, float]:
    """The inverse of :func:`to_axis`: (along, across) the heading ``axis_rad`` as (forward, right) at
    heading ``yaw_rad``."""
    d = yaw_rad - axis_rad
    c, s = math.cos(d), math.sin(d)
    return along_m * c + across_m * s, -along_m * s + across_m * c


#: What is kept between the airframe's turning circle and the back wall by any hold inside (m).
BACK_WALL_MARGIN_M = 0.1


def deepest_hold_m(box: Box, airframe: Airframe) -> float:
    """The deepest point past the entrance plane to hold at: the back wall's margin from the airframe's
    turning circle."""
    return box.depth_m - box.wall_thickness_m - airframe.radius_m - BACK_WALL_MARGIN_M


#: The share of the frame's width (height) kept clear beside (above and below) the opening where the exit is
#: waited for in view: the odometry's drift and the half turn's heading error move it by a few per cent.
VIEW_MARGIN_FRAC = 0.08


def exit_in_view_m(camera: CameraModel, window: Window, mount: CameraMount,
                   margin_frac: float = VIEW_MARGIN_FRAC) -> float:
    """The least distance (m) from the camera to the exit's plane at which all of the opening is in view,
    with ``margin_frac`` of the frame clear on every side, for a vehicle level on the entry line (its body
    origin on the opening's axis, facing out): the opening's centre lies where the camera's mount puts it,
    off the principal point by ``fy tan(tilt)`` and by the camera's offset from the body origin.  ``inf``
    when no distance fits it (a camera tilted so far that the opening's centre is within the margin of
    the frame's edge).  A narrow camera, a wide opening or a tilted mount need it farther than the
    paper's rig (466 px, 48 x 28 cm, level: 0.57 m; a camera of 564 px tilted down 7.5 deg, 1 cm above
    the body origin, and a 52 x 27 cm opening, rig-31-0: 0.96 m, its top the nearest the frame's edge)."""
    u0 = camera.cx
    v0 = camera.cy + camera.fy * math.tan(mount.tilt_rad)
    _, off_r, off_d = mount.offset_frd_m
    mx, my = margin_frac * camera.width, margin_frac * camera.height
    hw, hh = 0.5 * window.width_m, 0.5 * window.height_m
    # each side of the opening: its offset from the camera across the axis (m, toward that side) and the
    # pixels there are between where the centre lies and the frame's margin on that side
    sides = ((camera.fx, hw + off_r, u0 - mx), (camera.fx, hw - off_r, camera.width - mx - u0),
             (camera.fy, hh + off_d, v0 - my), (camera.fy, hh - off_d, camera.height - my - v0))
    need = 0.0
    for f, half_m, room_px in sides:
        if half_m <= 0.0:
            continue
        if room_px <= 0.0:
            return math.inf
        need = max(need, f * half_m / room_px)
    return need


def exit_view_m(box: Box, airframe: Airframe, thresholds: Thresholds, mount: CameraMount,
                camera: CameraModel | None = None, window: Window | None = None) -> float:
    """Where to wait for the exit, past the entrance plane: the camera, turned round, has it at the middle
    of Part 2's band (D_t3, D_t4), all of the opening in view with room for the odometry's drift (from the
    box's middle, 0.60 m, it fills 420-460 of the paper's 480 px, and a few centimetres of drift take a side
    out of view), or, with ``camera`` and ``window``, farther where this camera has all of it in view only
    from farther (:func:`exit_in_view_m`); never deeper than :func:`deepest_hold_m`."""
    at = thresholds.exit_depth_m
    if camera is not None and window is not None:
        at = max(at, exit_in_view_m(camera, window, mount))
    return min(at + mount.offset_frd_m[0], deepest_hold_m(box, airframe))


def hold_on_line(entry: EntryPath, tel: Telemetry, box: Box, airframe: Airframe, s: ControllerSettings,
                 yaw_rate_rad_s: float, along_m: float) -> BodyVelocity:
    """Hold position on the entry line (odometry), never drifting toward a wall while the exit is unseen:
    at ``along_m`` past the entrance plane (:func:`exit_view_m`), never nearer it than 0.3 m nor deeper
    than :func:`deepest_hold_m`."""
    if entry.centre is None or entry.axis_rad is None:
        return BodyVelocity(yaw_rate_rad_s=yaw_rate_rad_s)
    target = entry.point(min(max(along_m, 0.3), deepest_hold_m(box, airframe)))
    f, r, d = toward(target, tel.position_ned_m, tel.yaw_rad, s.inside_hold_gain_per_s, s.inside_hold_max_m_s)
    return BodyVelocity(f, r, d, yaw_rate_rad_s)


def odometry_drift_m(entry: EntryPath, fix: FloorHeightFix, s: ControllerSettings, position_ned_m,
                     t: float) -> tuple[float, float]:
    """How far (lateral, vertical) the odometry may have drifted since the entrance was last seen: a walk
    in time, and the turn's yaw-scale error over the distance to the entrance centre; vertically only since
    the box's floor last fixed the height, when it did."""
    seen = entry.last_seen_s if entry.last_seen_s is not None else t
    dist = entry.distance_to_centre(position_ned_m) if entry.centre is not None else 0.0
    walk = s.odometry_drift_m_s * max(0.0, t - seen)
    lateral = walk + s.odometry_yaw_error * math.pi * dist
    if fix.fixed_s is None:
        return lateral, walk
    return lateral, min(walk, s.range_fix_error_m + s.odometry_drift_m_s * max(0.0, t - max(seen, fix.fixed_s)))
