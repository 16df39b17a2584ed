"""Confirm the entrance over frames: the same place in the world while the camera moves (Part 1).

One frame cannot tell the opening from a flat dark print of its shape whose size happens to fit some
plausible range: the print's range is then wrong by the ratio of sizes.  Over frames it can.  Each
detection's metric centre (camera frame, from the four corners) is put in the odometry frame with the
vehicle's pose at the frame's exposure; the real entrance stays put there (to the odometry's drift and the
pose noise) while the camera moves, but a look-alike at ``k`` times the estimated range appears to move by
``(1 - 1/k)`` of the camera's own motion toward it, and laterally in proportion to the lateral motion.

:class:`EntranceConfirmer` is pure (time and pose passed in).  :meth:`~EntranceConfirmer.update` returns the
verdict for the newest detection: ``confirmed`` once ``min_frames`` detections within ``window_s`` lie
within ``tolerance`` of their median, the camera has moved at least ``min_baseline_m`` over them (no
motion, no proof: it stays unconfirmed, not rejected) and the estimate walks less than ``max_slope`` per
metre of that motion; ``contradicted`` when it walks more than ``contradiction_factor`` times that.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from companion.geometry import LEVEL_MOUNT, CameraMount


@dataclass(frozen=True)
class Verdict:
    """What the frames so far say about the newest detection."""

    confirmed: bool
    contradicted: bool
    frames: int
    spread_m: float
    baseline_m: float

    def as_extra(self) -> dict[str, float]:
        return {"confirmed": float(self.confirmed), "contradicted": float(self.contradicted),
                "confirm_frames": float(self.frames), "confirm_spread_m": self.spread_m,
                "confirm_baseline_m": self.baseline_m}


class EntranceConfirmer:
    """Track the detected entrance in the odometry frame (world NED of the vehicle's own odometry).

    ``tolerance_m + tolerance_frac * range`` is how far a detection may sit from the track's median (plus
    what ``max_slope`` allows); ``max_slope``: how far the estimate may walk per metre of camera motion
    (0.15: range errors up to ~18 %); ``mount``: where the camera sits on the body (tilt, offset).
    """

    def __init__(self, *, min_frames: int = 4, window_s: float = 2.0, min_baseline_m: float = 0.15,
                 tolerance_m: float = 0.05, tolerance_frac: float = 0.03, max_slope: float = 0.15,
                 contradiction_factor: float = 2.0, mount: CameraMount = LEVEL_MOUNT) -> None:
        if min_frames < 2 or window_s <= 0 or min_baseline_m < 0:
            raise ValueError("need min_frames >= 2, window_s > 0, min_baseline_m >= 0")
        self.min_frames, self.window_s = int(min_frames), float(window_s)
        self.min_baseline_m = float(min_baseline_m)
        self.tolerance_m, self.tolerance_frac = float(tolerance_m), float(tolerance_frac)
        self.contradiction_factor = float(contradiction_factor)
        self.max_slope = float(max_slope)
        self.mount = mount
        self._track: deque[tuple[float, np.ndarray, np.ndarray, float]] = deque()
        self._latched = False

    def reset(self) -> None:
        self._track.clear()
        self._latched = False

    def update(self, center_cam_m, time_s: float, position_ned_m, roll_rad: float, pitch_rad: float,
               yaw_rad: float) -> Verdict:
        """Add a detection (entrance centre in the camera frame, metres) seen from the vehicle pose
        (odometry position NED and attitude) at ``time_s``; the verdict for it."""
        c = np.asarray(center_cam_m, np.float64).reshape(3)
        p = np.asarray(position_ned_m, np.float64).reshape(3)
        if not (np.all(np.isfinite(c)) and np.all(np.isfinite(p)) and c[2] > 0):
            return Verdict(False, False, 0, float("inf"), 0.0)
        world = self.mount.camera_to_ned(c, p, roll_rad, pitch_rad, yaw_rad)
        if self._track and (time_s - self._track[-1][0] > self.window_s or time_s < self._track[-1][0]):
            self._track.clear()  # a gap (or time going back): start over
            self._latched = False
        while self._track and time_s - self._track[0][0] > self.window_s:
            self._track.popleft()
        self._track.append((float(time_s), world, p, float(c[2])))
        pts = np.array([w for _t, w, _p, _d in self._track])
        cams = np.array([q for _t, _w, q, _d in self._track])
        rng = float(np.median([d for _t, _w, _p, d in self._track]))
        med = np.median(pts, axis=0)
        spread = float(np.max(np.linalg.norm(pts - med, axis=1)))
        baseline = float(np.max(np.linalg.norm(cams - cams[-1], axis=1)))
        tol = self.tolerance_m + self.tolerance_frac * rng
        n = len(self._track)
        moved = baseline >= self.min_baseline_m
        # how much the estimate walks per metre the camera moves (least squares over the track): 0 for the
        # real entrance, 1 - 1/k for a look-alike at k times its estimated range
        slope = 0.0
        if moved:
            dp = cams - cams.mean(axis=0)
            dw = pts - pts.mean(axis=0)
            u = cams[-1] - cams[np.argmax(np.linalg.norm(cams - cams[-1], axis=1))]
            u = u / (np.linalg.norm(u) + 1e-12)
            sp = dp @ u
            slope = float(np.linalg.norm((sp[:, None] * dw).sum(axis=0)) / max(float(sp @ sp), 1e-12))
        confirmed = n >= self.min_frames and moved and spread <= tol + self.max_slope * baseline / 2 \
            and slope <= self.max_slope
        contradicted = n >= self.min_frames and moved and slope > self.contradiction_factor * self.max_slope \
            and spread > self.tolerance_m
        # once confirmed, it stays so while the detections stay where they were (an aligned vehicle hovers:
        # no motion, but nothing to doubt either)
        if confirmed:
            self._latched = True
        elif self._latched and spread <= tol and not contradicted:
            confirmed = True
        else:
            self._latched = False
        if contradicted:  # start over from the newest: a jump to another object, or a look-alike
            self._track = deque([self._track[-1]])
        return Verdict(bool(confirmed), bool(contradicted), n, spread if math.isfinite(spread) else float("inf"),
                       baseline)
