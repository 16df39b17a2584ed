"""Reusable harness: SITL-rendered frames (with the sensor model) plus the true entrance corners.

``pose_frames(scenario, distances, ...)`` teleports the vehicle (``World.set_pose``) to poses on the line
from the scenario's start toward the entrance centre, ``d`` metres from the entrance, with the heading
between facing the box and the start yaw, and renders one frame per pose.  The true corners come from
``World.project_entrance`` at the same pose (no latency, so they are exact).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.vision import quad as Q

ENTRANCE_NED = np.array([3.5, 0.0, -1.0])


@dataclass
class SitlFrame:
    scenario: str
    distance_m: float
    yaw_off_deg: float
    image: np.ndarray
    corners_px: np.ndarray     # true TL, TR, BR, BL
    center_px: tuple[float, float]
    in_image: bool

    def inside(self, margin_px: float = 3.0, width: int = 480, height: int = 360) -> bool:
        """All true corners at least ``margin_px`` inside the image (the detector reports only a wholly
        visible entrance)."""
        c = self.corners_px
        return bool(self.in_image and c[:, 0].min() >= margin_px and c[:, 1].min() >= margin_px
                    and c[:, 0].max() <= width - 1 - margin_px and c[:, 1].max() <= height - 1 - margin_px)


def pose_frames(scenario, distances=(4.5, 3.5, 2.5, 1.6), yaw_blend=(0.5,), repeats: int = 1,
                yaw_offsets_deg=()):
    """Frames from poses on the start -> entrance line (see module doc).

    The heading is ``facing + b * (start_yaw - facing)`` for each ``b`` in ``yaw_blend`` and also
    ``facing + o`` for each ``o`` in ``yaw_offsets_deg`` (views where the entrance leaves the image are
    kept, with ``in_image`` False: filter them out)."""
    from sitl.world import World

    out: list[SitlFrame] = []
    start = np.asarray(scenario.start.position_ned_m, float)
    yaw0 = float(scenario.start.yaw_rad)
    with World(scenario) as w:
        for d in distances:
            v = start - ENTRANCE_NED
            v /= np.linalg.norm(v)
            p = ENTRANCE_NED + d * v
            facing = math.atan2(-v[1], -v[0])
            yaws = [facing + b * math.atan2(math.sin(yaw0 - facing), math.cos(yaw0 - facing)) for b in yaw_blend]
            yaws += [facing + math.radians(o) for o in yaw_offsets_deg]
            for yaw in yaws:
                for k in range(repeats):
                    w.set_pose(p, yaw)
                    w.data.time += 0.05  # new noise / exposure state per frame
                    img = w.render_frame()
                    ev = w.project_entrance()
                    ctr = Q.diagonal_center(ev.corners_px)
                    out.append(SitlFrame(scenario.name, d, math.degrees(yaw - facing), img,
                                         np.asarray(ev.corners_px, float), ctr, ev.in_image))
    return out


def score(detector, frames, ok_px: float = 3.0, wrong_px: float = 5.0):
    """(found_ok, wrong, n, per-frame list of (frame, obs, err_px))."""
    found = wrong = 0
    rows = []
    for f in frames:
        obs = detector.detect(f.image)
        err = None
        if obs is not None:
            err = float(math.hypot(obs.center_px[0] - f.center_px[0], obs.center_px[1] - f.center_px[1]))
            if err <= ok_px:
                found += 1
            elif err > wrong_px:
                wrong += 1
        rows.append((f, obs, err))
    return found, wrong, len(frames), rows
