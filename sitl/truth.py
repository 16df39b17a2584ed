"""Ground truth for scoring: collisions, clearance to the box, inside / entered / passed through.

:class:`TruthTracker` keeps :class:`Truth` up to date while the world steps:

* **Collisions**: any contact (penetration) between the hull and the box, stand, room walls or ceiling, or
  the floor while airborne, is a :class:`Collision`, recorded once per contact episode (contacts with the
  same surface within :data:`COLLISION_GAP_S` of each other are one episode) with time, place, surface.
* **Clearance**: MuJoCo distance sensors between the hull and every box/stand primitive (cutoff
  :data:`CLEARANCE_MARGIN_M`, see ``sitl.model``) give the exact distance at every physics step; beyond
  the cutoff a conservative estimate from the box's bounding box is used.  (MuJoCo 4.0.1 ignores the geom
  ``gap`` attribute, so contact margins cannot be used for distances: they would inflate the hull.)
* **Inside**: the vehicle centre in the cavity (``inside_box``), the whole hull in it (``fully_inside``),
  ``entered`` once fully inside, ``exited`` once fully out in front of the entrance again after that.

:class:`TruePose` and :class:`EntranceView` are the true pose and the true entrance corners in the camera.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sitl.layout import Rows, WorldLayout, quat_matrix

__all__ = ["CLEARANCE_MARGIN_M", "COLLISION_GAP_S", "Collision", "EntranceView", "TruePose", "Truth",
           "TruthTracker"]

#: Distance within which the clearance sensors report hull-to-box distances exactly.
CLEARANCE_MARGIN_M = 0.25
#: Contacts with one surface less than this far apart (s) belong to the same collision episode.
COLLISION_GAP_S = 0.25


@dataclass(frozen=True)
class Collision:
    """A contact episode between the vehicle hull and the world (recorded when it starts)."""

    time_s: float
    surface: str                 # collision geom name, e.g. "box/front_top", "stand", "room/wall_far"
    part: str                    # "box" | "stand" | "room"
    point_ned_m: tuple[float, float, float]
    vehicle_ned_m: tuple[float, float, float]
    speed_m_s: float             # vehicle speed just before the contact (start of the control period)
    penetration_m: float


@dataclass(frozen=True)
class TruePose:
    time_s: float
    position_ned_m: tuple[float, float, float]
    quat_wxyz: tuple[float, float, float, float]
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    velocity_ned_m_s: tuple[float, float, float]
    rates_body_rad_s: tuple[float, float, float]

    @property
    def R(self) -> np.ndarray:
        """Body (FRD) -> world (NED) rotation."""
        return quat_matrix(self.quat_wxyz)


@dataclass
class Truth:
    """Ground truth for scoring, updated while the world steps.

    * ``collisions``: every contact episode (see :class:`Collision`);
    * ``clearance_m``: current hull-to-box/stand distance (exact below :data:`CLEARANCE_MARGIN_M`);
      ``min_clearance_m`` (+ time, surface): its minimum since the start (negative = penetration);
    * ``inside_box``: the vehicle centre is in the cavity; ``fully_inside``: the whole hull is;
      ``entered``: it has been fully inside; ``exited``/``passed_through``: after that it was fully out
      in front of the entrance again;
    * ``entry_offset_m`` / ``exit_offset_m``: where the vehicle centre crossed the entrance plane (box
      frame: right and down of the entrance centre), first on the way in, last on the way out (None until
      it has).
    """

    collisions: list[Collision] = field(default_factory=list)
    clearance_m: float = math.inf
    min_clearance_m: float = math.inf
    min_clearance_time_s: float = math.nan
    min_clearance_surface: str = ""
    inside_box: bool = False
    fully_inside: bool = False
    entered: bool = False
    exited: bool = False
    entered_time_s: float = math.nan
    exited_time_s: float = math.nan
    entry_offset_m: tuple[float, float] | None = None
    exit_offset_m: tuple[float, float] | None = None

    @property
    def passed_through(self) -> bool:
        return self.entered and self.exited

    @property
    def collided(self) -> bool:
        return bool(self.collisions)


@dataclass(frozen=True)
class EntranceView:
    """The true projection of the entrance corners into the current camera."""

    side: str                    # "outside" | "inside"
    corners_px: np.ndarray       # 4 x 2, TL, TR, BR, BL (NaN where behind the camera)
    center_px: tuple[float, float] | None
    depth_m: float               # distance along the optical axis to the entrance centre
    in_front: bool               # all corners in front of the camera
    in_image: bool               # all corners inside the image


#: Geom kinds for the contact scan.
_OTHER, _BOX, _STAND, _FLOOR, _ROOM = 0, 1, 2, 3, 4


class TruthTracker:
    """Updates :attr:`truth` from the MuJoCo state: call :meth:`update_inside` once per control period
    (before the physics steps), :meth:`begin_period`, then :meth:`after_physics_step` after every physics
    step and :meth:`end_period` after the last."""

    def __init__(self, model, data, layout: WorldLayout, hull_geom: int, hull_half_m: tuple[float, float, float],
                 stand: bool) -> None:
        self.data = data
        self.layout = layout
        self.hull_id = hull_geom
        self.truth = Truth()
        self._names = [model.geom(i).name for i in range(model.ngeom)]
        kind = []
        for n in self._names:
            kind.append(_BOX if n.startswith("box/") else _STAND if n == "stand" else
                        _FLOOR if n == "room/floor" else _ROOM if n.startswith("room/") else _OTHER)
        self._kind = kind
        self._touching: set[int] = set()
        self._last_touch: dict[int, float] = {}
        lo, hi = layout.cavity_bounds()
        self._cav_lo, self._cav_hi = tuple(lo.tolist()), tuple(hi.tolist())
        self._half = hull_half_m
        self._hull_r = math.sqrt(sum(h * h for h in hull_half_m))
        # box-frame AABB of the box and stand together
        self._aabb = ((0.0, -layout.W / 2, -layout.H / 2),
                      (layout.D, layout.W / 2, layout.H / 2 if not stand else layout.entrance_height_m))
        self._sens_names = [model.sensor(i).name.split("/", 1)[1] for i in range(model.nsensor)]
        self._nsens = model.nsensor
        self._best = math.inf
        self._surface = ""
        self._v_start = (0.0, 0.0, 0.0)
        self._airborne = False
        self._last_box_x: float | None = None  # the vehicle centre's box-frame x at the last period

    # -- per control period ---------------------------------------------------------------------------
    def begin_period(self, v_start: tuple[float, float, float], airborne: bool) -> None:
        """Before the physics steps: the vehicle's velocity (collision speed) and whether it flies."""
        self._best = math.inf
        self._v_start = v_start
        self._airborne = airborne

    def after_physics_step(self) -> None:
        d = self.data
        if self._nsens:
            sd = d.sensordata[:self._nsens].tolist()
            mn = min(sd)
            if mn < self._best:
                self._best = mn
                self._surface = self._sens_names[sd.index(mn)]
        if d.ncon:
            self._scan_contacts()
        elif self._touching:
            tn = float(d.time)
            self._touching = {g for g in self._touching if tn - self._last_touch[g] <= COLLISION_GAP_S}

    def end_period(self, x: float, y: float, z: float) -> None:
        """After the physics steps (``x, y, z``: the position at the start of the period)."""
        best = self._best
        if best >= CLEARANCE_MARGIN_M:
            best = self._approx_clearance(x, y, z)
            self._surface = ""
        tr = self.truth
        tr.clearance_m = best
        if best < tr.min_clearance_m:
            tr.min_clearance_m = best
            tr.min_clearance_time_s = float(self.data.time)
            tr.min_clearance_surface = self._surface

    # -- contacts -----------------------------------------------------------------------------------------
    def _scan_contacts(self) -> None:
        d = self.data
        n = d.ncon
        con = d.contact
        geoms = con.geom[:n].tolist()
        dists = con.dist[:n].tolist()
        hull = self.hull_id
        kind = self._kind
        touching = set()
        airborne = self._airborne
        for g1, g2 in geoms:
            if g1 == hull:
                other = g2
            elif g2 == hull:
                other = g1
            else:
                continue
            k = kind[other]
            if k == _FLOOR and not airborne:
                continue
            if k:
                touching.add(other)
        t = float(d.time)
        for g in touching:
            self._last_touch[g] = t
        new = touching - self._touching
        if new:
            self._record_collisions(new, geoms, dists)
        # an episode lasts while contacts with the surface recur within COLLISION_GAP_S (contacts flicker
        # on and off while the vehicle pushes against a wall)
        self._touching = {g for g, tl in self._last_touch.items() if t - tl <= COLLISION_GAP_S}

    def _record_collisions(self, new: set[int], geoms: list, dists: list) -> None:
        d = self.data
        pos = d.qpos[:3].tolist()
        speed = math.sqrt(sum(v * v for v in self._v_start))  # before the contact slowed it
        for i, ((g1, g2), dist) in enumerate(zip(geoms, dists)):
            other = g2 if g1 == self.hull_id else g1
            if other in new:
                new.discard(other)
                k = self._kind[other]
                part = "box" if k == _BOX else "stand" if k == _STAND else "room"
                pt = tuple(float(v) for v in d.contact.pos[i])
                self.truth.collisions.append(Collision(float(d.time), self._names[other], part,
                                                       pt, tuple(pos), speed, float(-dist)))  # type: ignore[arg-type]

    # -- clearance and inside ---------------------------------------------------------------------------
    def _approx_clearance(self, x: float, y: float, z: float) -> float:
        """Conservative distance from the hull to the box+stand bounding box (used beyond the sensor cutoff)."""
        bx, by, bz = self.layout.box_xyz(x, y, z)
        (lx, ly, lz), (hx, hy, hz) = self._aabb
        ex = lx - bx if bx < lx else bx - hx if bx > hx else 0.0
        ey = ly - by if by < ly else by - hy if by > hy else 0.0
        ez = lz - bz if bz < lz else bz - hz if bz > hz else 0.0
        return max(math.sqrt(ex * ex + ey * ey + ez * ez) - self._hull_r, CLEARANCE_MARGIN_M)

    def update_inside(self, x: float, y: float, z: float, R: Rows, t: float) -> bool:
        """Update inside/entered/exited from the pose; True if the vehicle centre is in the cavity."""
        bx, by, bz = self.layout.box_xyz(x, y, z)
        c, s = self.layout.yaw_cs
        lo, hi = self._cav_lo, self._cav_hi
        inside = lo[0] < bx < hi[0] and lo[1] < by < hi[1] and lo[2] < bz < hi[2]
        tr = self.truth
        tr.inside_box = inside
        # hull extents along the box axes
        hx, hy, hz = self._half
        ext = []
        for axis in ((c, s, 0.0), (-s, c, 0.0), (0.0, 0.0, 1.0)):
            e = 0.0
            for j, hh in enumerate((hx, hy, hz)):
                e += abs(axis[0] * R[0][j] + axis[1] * R[1][j] + axis[2] * R[2][j]) * hh
            ext.append(e)
        fully = (lo[0] + ext[0] <= bx <= hi[0] - ext[0] and lo[1] + ext[1] <= by <= hi[1] - ext[1]
                 and lo[2] + ext[2] <= bz <= hi[2] - ext[2])
        tr.fully_inside = fully
        if fully and not tr.entered:
            tr.entered = True
            tr.entered_time_s = t
        if tr.entered and not tr.exited and bx + ext[0] < 0.0:
            tr.exited = True
            tr.exited_time_s = t
        last = self._last_box_x
        if last is not None and (last < 0.0) != (bx < 0.0) and abs(by) < self.layout.W / 2:
            if bx >= 0.0 and tr.entry_offset_m is None:
                tr.entry_offset_m = (by, bz)
            elif bx < 0.0:
                tr.exit_offset_m = (by, bz)
        self._last_box_x = bx
        return inside
