"""The entry path in the vehicle's odometry frame: where the entrance is, the line flown in along, and
the way back out along the same line (the fallback when the exit is not seen from inside).

The entrance centre is estimated in the odometry frame (NED axes of the vehicle's own odometry) from
each observation while the vehicle aligns and closes in: ``p_odo + R_z(yaw_odo) (forward, right, down)``
of the level-frame errors, averaged.  The entry line runs from where the vehicle stood when it was
aligned through that centre (horizontal direction ``axis``, at the entrance's height).

:meth:`EntryPath.retrace` plans the way out: along the line to ``out_m`` beyond the entrance plane (the
controller flies it held on the line, back onto it first where it is far off: :mod:`.track`).  It is
refused (None) when the odometry cannot be trusted to find the opening again: the drift the odometry may
have accumulated since the entrance was last seen exceeds the clearance budget (the gap between the
airframe and the opening's edges).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

Vec3 = tuple[float, float, float]


def rot_z2(yaw: float, x: float, y: float) -> tuple[float, float]:
    c, s = math.cos(yaw), math.sin(yaw)
    return c * x - s * y, s * x + c * y


def level_delta(target: Vec3, position: Vec3, yaw_rad: float) -> Vec3:
    """The odometry-frame displacement target - position as (forward, right, down) at heading yaw."""
    dx, dy, dz = (target[0] - position[0], target[1] - position[1], target[2] - position[2])
    f, r = rot_z2(-yaw_rad, dx, dy)
    return (f, r, dz)


def toward(target: Vec3, position: Vec3, yaw_rad: float, gain_per_s: float, max_m_s: float) -> Vec3:
    """The level-frame velocity (forward, right, down) that closes on ``target`` from ``position``: P of
    :func:`level_delta`, each axis clipped to ``max_m_s``."""
    return tuple(max(-max_m_s, min(max_m_s, gain_per_s * v)) for v in level_delta(target, position, yaw_rad))


@dataclass
class EntryPath:
    """The entrance centre (odometry NED) estimated from sightings, and the line flown in along."""

    centre: Vec3 | None = None
    sightings: int = 0
    start: Vec3 | None = None
    axis_rad: float | None = None
    last_seen_s: float | None = None

    def sight(self, position: Vec3, yaw_rad: float, level_errors: Vec3, t: float, weight: float = 0.3) -> None:
        """One observation: the entrance centre at ``level_errors`` (forward, right, down) from the camera."""
        f, r, d = level_errors
        dx, dy = rot_z2(yaw_rad, f, r)
        p = (position[0] + dx, position[1] + dy, position[2] + d)
        if self.centre is None:
            self.centre = p
        else:
            a = max(weight, 1.0 / (self.sightings + 1))
            self.centre = tuple(c + a * (q - c) for c, q in zip(self.centre, p))  # type: ignore[assignment]
        self.sightings += 1
        self.last_seen_s = t

    def explains(self, position: Vec3, yaw_rad: float, level_errors: Vec3, gate_m: float) -> bool:
        """A detection at ``level_errors`` (forward, right, down) from ``position``, ``yaw_rad`` lies within
        ``gate_m`` plus a quarter of its range of the estimated centre (True while none is known).  The
        allowance grows with the range: the odometry's drift and the depth's error grow with it."""
        if self.centre is None:
            return True
        f, r, d = level_errors
        dx, dy = rot_z2(yaw_rad, f, r)
        miss = math.dist((position[0] + dx, position[1] + dy, position[2] + d), self.centre)
        return miss < gate_m + 0.25 * f

    def begin(self, position: Vec3) -> None:
        """The vehicle sets off from ``position`` toward the entrance: fix the line."""
        assert self.centre is not None
        self.start = position
        self.axis_rad = math.atan2(self.centre[1] - position[1], self.centre[0] - position[0])

    def point(self, s_m: float) -> Vec3:
        """The point ``s_m`` along the line past the entrance centre (negative: outside), at its height."""
        assert self.centre is not None and self.axis_rad is not None
        return (self.centre[0] + s_m * math.cos(self.axis_rad), self.centre[1] + s_m * math.sin(self.axis_rad),
                self.centre[2])

    def along_and_off(self, position: Vec3) -> tuple[float, float, float]:
        """(distance past the entrance plane along the line, lateral offset, vertical offset) of ``position``."""
        assert self.centre is not None and self.axis_rad is not None
        dx, dy = position[0] - self.centre[0], position[1] - self.centre[1]
        along, lateral = rot_z2(-self.axis_rad, dx, dy)
        return along, lateral, position[2] - self.centre[2]

    def retrace(self, out_m: float, lateral_budget_m: float, vertical_budget_m: float,
                lateral_drift_m: float, vertical_drift_m: float) -> Vec3 | None:
        """Where the way out along the entry line ends, ``out_m`` outside the entrance plane, or None when the
        odometry is not good enough (see module)."""
        if self.centre is None or self.axis_rad is None:
            return None
        if lateral_drift_m >= lateral_budget_m or vertical_drift_m >= vertical_budget_m:
            return None
        return self.point(-out_m)

    def distance_to_centre(self, position: Vec3) -> float:
        assert self.centre is not None
        return float(np.linalg.norm(np.subtract(position, self.centre)))
