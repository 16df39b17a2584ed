"""Re-acquiring an entrance lost outside the box during ALIGN: which way to move before searching again.

An entrance lost *far* away (its filtered depth above ``close_in_beyond_m``, placed in the odometry frame
by ``close_in_min_sightings`` sightings or more) went out of view by missed detections (Part 1 sees an
opening whose inside is lit about as the room only near or in glimpses), not by the vehicle's being too
close or too far off-centre: backing off would take the vehicle away from where the detector sees it.
The vehicle closes in instead, along the line toward the entrance's odometry estimate, by up to
``close_in_step_m``, never nearer than ``close_in_stop_m`` to it and at most ``close_in_budget_m`` in all,
inside the height window; then it searches there (the search starts on the bearing to the estimate).

An entrance lost *near* left the view by the vehicle's being too close (under D_t1) or off-centre (its
centre last seen near the image's border): back off ``back_off_m`` along the present heading, no further
behind the start than :class:`.search.StartLine` allows.  An entrance lost centred and not too close was
*missed* by the detector (glimpses at 3-8 fps): the vehicle searches from where it is, as it does with no
move left either way.

A search whose narrow swing at the present height saw nothing, after glimpses placed the entrance in the
odometry frame, advances once toward that estimate (:func:`close_in`: the same move, stop distance and
budget) and flies the rest of its plan from there: Part 1 sees an entrance whose inside is lit about as
the room only from nearer.  With no estimate it does not advance: a blind step along the start heading
before the other heights changes the elevation of an entrance above or below the view, which the heights
were to find (hard-7-36, hard-7-47: found at the first other height from the start, never after a 0.5 m
advance).  Pure, no state.
"""

from __future__ import annotations

import math

from companion.config import CameraModel
from companion.control.decisions import ControllerSettings
from companion.control.entry import EntryPath, Vec3, level_delta
from companion.control.search import HeightWindow, StartLine
from vehicles.base import Telemetry

#: a move shorter than this is not worth making: search from where the vehicle is
MIN_MOVE_M = 0.05


def how_lost(depth_m: float | None, centre_px: tuple[float, float] | None, entry: EntryPath,
             camera: CameraModel, too_close_m: float, s: ControllerSettings) -> str:
    """How the entrance went out of view: ``far`` (lost far away and placed well enough to close in on),
    ``near`` (it left the view: closer than ``too_close_m``, or last seen with its centre in the outer
    ``lost_edge_fraction`` of the image: too far off-centre) or ``missed`` (centred and not too close:
    missed detections, nothing to move for)."""
    if depth_m is not None and depth_m > s.close_in_beyond_m and entry.centre is not None \
            and entry.sightings >= s.close_in_min_sightings:
        return "far"
    if depth_m is None or centre_px is None or depth_m < too_close_m:
        return "near"
    off = max(abs(centre_px[0] - camera.cx) / camera.width, abs(centre_px[1] - camera.cy) / camera.height)
    return "near" if off > s.lost_edge_fraction else "missed"


def close_in(centre: Vec3, tel: Telemetry, heights: HeightWindow | None, s: ControllerSettings,
             closed_in_m: float) -> tuple[Vec3, float] | None:
    """The move (forward, right, down in the level frame) toward ``centre`` (odometry NED) and its
    horizontal length, or None when the stop distance or the budget (``closed_in_m`` used) leaves none."""
    p = tel.position_ned_m
    dist = math.dist(centre[:2], p[:2])
    step = min(s.close_in_step_m, dist - s.close_in_stop_m, s.close_in_budget_m - closed_in_m)
    if step < MIN_MOVE_M:
        return None
    k = step / dist
    target = (p[0] + k * (centre[0] - p[0]), p[1] + k * (centre[1] - p[1]), p[2] + k * (centre[2] - p[2]))
    f, r, d = level_delta(target, p, tel.yaw_rad)
    down = heights.guard_move(d, tel.height_m) if heights else min(d, 0.0)
    return (f, r, down), step


def back_off(tel: Telemetry, heights: HeightWindow | None, start_line: StartLine | None,
             s: ControllerSettings) -> Vec3 | None:
    """The back-off move (forward, right, down), or None when the start line leaves none (and the height
    window asks for no climb)."""
    down = heights.guard_move(0.0, tel.height_m) if heights else 0.0
    back = start_line.back_off_m(tel, s.back_off_m) if start_line else s.back_off_m
    if back < MIN_MOVE_M and abs(down) < MIN_MOVE_M:
        return None
    return (-back, 0.0, down)

