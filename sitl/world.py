"""The SITL world: the paper's box on a stand in a room, a Tello-class quad, a camera, all in MuJoCo.

World frame
-----------
World **NED**, metres: origin on the floor at the paper's reference start point; **x north** = forward,
toward the box; **y east** = right; **z down**; the floor is the plane z = 0 (heights are -z).  MuJoCo runs
directly in this frame: gravity is ``(0, 0, +9.81)``, so no axis conversion exists anywhere.  The vehicle's
body frame is **FRD** (x forward, y right, z down) and its MuJoCo quaternion is body -> world.  Yaw is NED
yaw (clockwise-positive seen from above).

The box (``companion.config.Box``, 0.75 wide across y x 0.75 high x 1.20 deep along x, walls 1 cm) stands
on a stand with its front (entrance) face's **outer plane at x = front_x_m (3.5 m)**, centred at
y = center_y_m (0), the entrance (``Window`` 0.48 x 0.28 m) centred on the front face with its centre
``entrance_height_m`` (1.0 m) above the floor, i.e. at z = -1.0.  The box may be yawed about the entrance
centre (``box.yaw_rad``).  It is closed except for the entrance.  The room spans x in [-2.5, 7], y in
[-4, 4] and is 3 m high (floor, four walls, ceiling).  All of these come from the scenario
(:class:`sitl.scenarios.Scenario`).

**Box frame** (used by the helpers): origin at the entrance centre on the outer front plane, x_b into the
box (the box's heading), y_b right, z_b down.  The box occupies x_b in [0, depth], |y_b| <= width/2,
|z_b| <= height/2; its cavity is that minus the wall thickness; the stand fills the space from the box
bottom to the floor (inset 8-10 cm).

Entrance corners (:meth:`WorldLayout.entrance_corners`) are returned TL, TR, BR, BL *as seen from the side
the camera is on*: from outside (looking along +x_b) TL is (0, -w/2, -h/2) in the box frame; from inside
(looking along -x_b, at the inner plane x_b = thickness) TL is (t, +w/2, -h/2).  Ground truth for scoring:
:meth:`World.pose` (true pose), :meth:`World.camera_pose`, :meth:`World.project_entrance` (true corners in
the current camera, with distortion if the camera model has it) and :attr:`World.truth`
(:class:`Truth`: collisions, clearance, inside/entered/passed-through).

What is modelled
----------------
* **Geometry and textures**: every surface is a visual mesh quad (group 0) with explicit texture coordinates
  (``sitl.textures``); collisions use separate invisible primitives (group 3: thin boxes for the box walls,
  including the four pieces of the front wall around the entrance, a box for the stand, half-space planes
  for the room).  The vehicle hull (group 4) is invisible to its own camera.
* **Lighting**: directional lights from above (a key light toward the box, a fill light back toward the
  start, more from random directions) and an ambient term, seeded; no shadows, so the inside of the box is
  made dim by its materials (``lighting.box_interior``; also the cut edge around the entrance), which take
  most of their light from emission rather than from the lights, so that no inner face (say the floor seen
  from above) outshines the front face through the walls: seen from outside the opening is darker than its
  frame (about 0.5x); seen from inside it is brighter (the lit room, about 2x).
* **Vehicle**: a free body (80 g, 17 x 17 x 5 cm box hull) driven by ``sitl.dynamics`` (inner loop,
  odometry, autopilot), drag with wind and gusts, proximity aerodynamics (``sitl.aero``).  Physics at
  ``1 / physics.timestep_s`` (500 Hz), the flight controller every ``control_decimation`` steps (250 Hz).
* **Collisions and clearance**: MuJoCo distance sensors between the hull and every box/stand collision geom
  (cutoff :data:`CLEARANCE_MARGIN_M`) give the exact hull-to-box clearance at every physics step (beyond
  the cutoff a conservative estimate from the box's bounding box is used); any contact (penetration)
  between the hull and the box, stand, room walls or ceiling, or the floor while airborne, is a collision,
  recorded once per contact episode (contacts with the same surface within :data:`COLLISION_GAP_S` of
  each other are one episode) with its time, place and surface.  (Note: MuJoCo 4.0.1 ignores the
  geom ``gap`` attribute, so contact margins cannot be used for distances: they would inflate the hull.)
* **Camera**: exposures every 1/fps of sim time (at the first physics step at or after k / fps), rendered only
  while :attr:`World.streaming` is on, delivered ``latency_s`` later (see :meth:`World.pop_delivered`).
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass, field
from typing import Callable

from sitl import render as _render  # sets MUJOCO_GL before mujoco is imported

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from companion.geometry import body_from_camera, rot_z  # noqa: E402
from sitl import aero  # noqa: E402
from sitl.dynamics import Autopilot, Gusts, InnerLoop, Mode, Odometry, ou_step  # noqa: E402
from sitl.scenarios import Scenario  # noqa: E402
from sitl.textures import world_textures  # noqa: E402

__all__ = [
    "CLEARANCE_MARGIN_M",
    "Collision",
    "EntranceView",
    "RenderedFrame",
    "TruePose",
    "Truth",
    "World",
    "WorldLayout",
]

#: Distance within which the clearance sensors report hull-to-box distances exactly.
CLEARANCE_MARGIN_M = 0.25
#: Interior materials: diffuse scale and emission (see build_mjcf): lit mostly "from the entrance".
INTERIOR_DIFFUSE = 0.33
INTERIOR_EMISSION = 1.2
#: Contacts with one surface less than this far apart (s) belong to the same collision episode.
COLLISION_GAP_S = 0.25
CAMERA_NAME = "fpv"
VEHICLE_BODY = "vehicle"
HULL_GEOM = "vehicle/hull"


# --------------------------------------------------------------------------------------------------
# Geometry


@dataclass(frozen=True)
class Quad:
    """A visual mesh: vertices (world), texture coordinates, triangles, one normal, a material."""

    name: str
    material: str
    vertices: np.ndarray  # N x 3
    uv: np.ndarray        # N x 2
    faces: np.ndarray     # M x 3
    normal: np.ndarray    # 3


@dataclass(frozen=True)
class CollisionBox:
    name: str
    part: str  # "box" | "stand"
    center: np.ndarray
    half: np.ndarray
    yaw: float


class WorldLayout:
    """The world's geometry (world NED) computed from a scenario: box pose, surfaces, entrance corners."""

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        b = scenario.box
        self.box = b.shape
        self.window = scenario.window
        self.origin = np.array([b.front_x_m, b.center_y_m, -b.entrance_height_m], dtype=np.float64)
        self.yaw = float(b.yaw_rad)
        self.R = rot_z(self.yaw)  # box frame -> world
        self.W, self.H, self.D = self.box.width_m, self.box.height_m, self.box.depth_m
        self.t = self.box.wall_thickness_m
        self.w, self.h = self.window.width_m, self.window.height_m
        self.entrance_height_m = b.entrance_height_m

    # -- frames -------------------------------------------------------------------------------------
    def to_world(self, p_box: np.ndarray) -> np.ndarray:
        """Box-frame points (N x 3 or 3) to world NED."""
        p = np.asarray(p_box, dtype=np.float64)
        return p @ self.R.T + self.origin

    def to_box(self, p_world: np.ndarray) -> np.ndarray:
        p = np.asarray(p_world, dtype=np.float64)
        return (p - self.origin) @ self.R

    # -- entrance -----------------------------------------------------------------------------------
    def entrance_corners(self, side: str = "outside", plane: str = "near") -> np.ndarray:
        """Entrance corners TL, TR, BR, BL (4 x 3, world NED) as seen from ``side`` ('outside'/'inside').

        Outside: looking along +x_b; inside: looking along -x_b (so left and right swap).  ``plane`` picks
        the wall face the corners lie on: 'near' (default) is the face on the viewer's side (outer plane
        x_b = 0 from outside, inner plane x_b = t from inside); 'far' is the other one.  Seen from inside,
        the room visible through the opening is bounded by the *far* (outer) edge; the rim between the two
        appears as a band about t * f * r / D^2 px wide (2.6 px at 0.65 m for the side edges).
        """
        w, h = self.w / 2, self.h / 2
        if side not in ("outside", "inside"):
            raise ValueError("side must be 'outside' or 'inside'")
        if plane not in ("near", "far"):
            raise ValueError("plane must be 'near' or 'far'")
        x = 0.0 if (side == "outside") == (plane == "near") else self.t
        if side == "outside":
            pts = [(x, -w, -h), (x, w, -h), (x, w, h), (x, -w, h)]
        else:
            pts = [(x, w, -h), (x, -w, -h), (x, -w, h), (x, w, h)]
        return self.to_world(np.array(pts, dtype=np.float64))

    @property
    def entrance_center(self) -> np.ndarray:
        return self.origin.copy()

    @property
    def entrance_normal(self) -> np.ndarray:
        """Unit vector out of the box through the entrance (world), i.e. -x_b."""
        return -self.R[:, 0]

    # -- collision primitives ---------------------------------------------------------------------------
    def collision_boxes(self) -> list[CollisionBox]:
        W, H, D, t, w, h = self.W, self.H, self.D, self.t, self.w, self.h
        out = []

        def add(name: str, part: str, lo: tuple, hi: tuple) -> None:
            lo_, hi_ = np.array(lo, float), np.array(hi, float)
            out.append(CollisionBox(name, part, self.to_world((lo_ + hi_) / 2), (hi_ - lo_) / 2, self.yaw))

        add("box/front_left", "box", (0, -W / 2, -H / 2), (t, -w / 2, H / 2))
        add("box/front_right", "box", (0, w / 2, -H / 2), (t, W / 2, H / 2))
        add("box/front_top", "box", (0, -w / 2, -H / 2), (t, w / 2, -h / 2))
        add("box/front_bottom", "box", (0, -w / 2, h / 2), (t, w / 2, H / 2))
        add("box/back", "box", (D - t, -W / 2, -H / 2), (D, W / 2, H / 2))
        add("box/left", "box", (t, -W / 2, -H / 2), (D - t, -W / 2 + t, H / 2))
        add("box/right", "box", (t, W / 2 - t, -H / 2), (D - t, W / 2, H / 2))
        add("box/lid", "box", (t, -W / 2 + t, -H / 2), (D - t, W / 2 - t, -H / 2 + t))
        add("box/floor", "box", (t, -W / 2 + t, H / 2 - t), (D - t, W / 2 - t, H / 2))
        if self.scenario.box.stand and self.entrance_height_m - H / 2 > 0.005:
            ix, iy = min(0.1, D / 4), min(0.08, W / 4)
            add("stand", "stand", (ix, -W / 2 + iy, H / 2), (D - ix, W / 2 - iy, self.entrance_height_m))
        return out

    def cavity_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Box-frame (lo, hi) of the inside of the box."""
        t = self.t
        return (np.array([t, -self.W / 2 + t, -self.H / 2 + t]),
                np.array([self.D - t, self.W / 2 - t, self.H / 2 - t]))

    # -- visual quads ---------------------------------------------------------------------------------
    def visual_quads(self) -> list[Quad]:
        W, H, D, t, w, h = self.W, self.H, self.D, self.t, self.w, self.h
        quads: list[Quad] = []

        def rect(name: str, mat: str, corners: list, uv: list, normal_b: tuple) -> None:
            v = self.to_world(np.array(corners, float))
            n = self.R @ np.array(normal_b, float)
            quads.append(_make_quad(name, mat, v, np.array(uv, float), np.array([[0, 1, 2], [0, 2, 3]]), n))

        def holed(name: str, mat: str, x: float, fw: float, fh: float, normal_b: tuple, mirror: bool) -> None:
            # outer rectangle fw x fh around the entrance w x h, in the plane x_b = x
            o = [(x, -fw / 2, -fh / 2), (x, fw / 2, -fh / 2), (x, fw / 2, fh / 2), (x, -fw / 2, fh / 2)]
            i = [(x, -w / 2, -h / 2), (x, w / 2, -h / 2), (x, w / 2, h / 2), (x, -w / 2, h / 2)]
            pts = np.array(o + i, float)
            u = (pts[:, 1] + fw / 2) / fw
            if mirror:
                u = 1.0 - u
            uv = np.stack([u, (pts[:, 2] + fh / 2) / fh], axis=1)
            faces = []
            for k in range(4):
                k1 = (k + 1) % 4
                faces += [[k, k1, 4 + k1], [k, 4 + k1, 4 + k]]
            n = self.R @ np.array(normal_b, float)
            quads.append(_make_quad(name, mat, self.to_world(pts), uv, np.array(faces), n))

        # outer faces
        holed("box/outer_front", "box_outer_front", 0.0, W, H, (-1, 0, 0), mirror=False)
        rect("box/outer_back", "box_outer_side", [(D, W / 2, -H / 2), (D, -W / 2, -H / 2), (D, -W / 2, H / 2),
                                                  (D, W / 2, H / 2)], [(0, 0), (1, 0), (1, 1), (0, 1)], (1, 0, 0))
        rect("box/outer_left", "box_outer_side", [(D, -W / 2, -H / 2), (0, -W / 2, -H / 2), (0, -W / 2, H / 2),
                                                  (D, -W / 2, H / 2)], [(0, 0), (1, 0), (1, 1), (0, 1)], (0, -1, 0))
        rect("box/outer_right", "box_outer_side", [(0, W / 2, -H / 2), (D, W / 2, -H / 2), (D, W / 2, H / 2),
                                                   (0, W / 2, H / 2)], [(0, 0), (1, 0), (1, 1), (0, 1)], (0, 1, 0))
        rect("box/outer_top", "box_outer_top", [(D, -W / 2, -H / 2), (D, W / 2, -H / 2), (0, W / 2, -H / 2),
                                                (0, -W / 2, -H / 2)], [(0, 0), (1, 0), (1, 1), (0, 1)], (0, 0, -1))
        rect("box/outer_bottom", "box_outer_side", [(0, -W / 2, H / 2), (0, W / 2, H / 2), (D, W / 2, H / 2),
                                                    (D, -W / 2, H / 2)], [(0, 0), (1, 0), (1, 1), (0, 1)], (0, 0, 1))
        # inner faces (cavity), dim material
        Wi, Hi = W - 2 * t, H - 2 * t
        holed("box/inner_front", "box_inner_front", t, Wi, Hi, (1, 0, 0), mirror=True)
        rect("box/inner_back", "box_inner_back", [(D - t, -Wi / 2, -Hi / 2), (D - t, Wi / 2, -Hi / 2),
                                                  (D - t, Wi / 2, Hi / 2), (D - t, -Wi / 2, Hi / 2)],
             [(0, 0), (1, 0), (1, 1), (0, 1)], (-1, 0, 0))
        rect("box/inner_left", "box_inner_side", [(D - t, -Wi / 2, -Hi / 2), (t, -Wi / 2, -Hi / 2),
                                                  (t, -Wi / 2, Hi / 2), (D - t, -Wi / 2, Hi / 2)],
             [(1, 0), (0, 0), (0, 1), (1, 1)], (0, 1, 0))
        rect("box/inner_right", "box_inner_side", [(t, Wi / 2, -Hi / 2), (D - t, Wi / 2, -Hi / 2),
                                                   (D - t, Wi / 2, Hi / 2), (t, Wi / 2, Hi / 2)],
             [(1, 0), (0, 0), (0, 1), (1, 1)], (0, -1, 0))
        rect("box/inner_lid", "box_inner_lid", [(t, -Wi / 2, -Hi / 2), (t, Wi / 2, -Hi / 2),
                                                (D - t, Wi / 2, -Hi / 2), (D - t, -Wi / 2, -Hi / 2)],
             [(0, 0), (1, 0), (1, 1), (0, 1)], (0, 0, 1))
        rect("box/inner_floor", "box_inner_floor", [(D - t, -Wi / 2, Hi / 2), (D - t, Wi / 2, Hi / 2),
                                                    (t, Wi / 2, Hi / 2), (t, -Wi / 2, Hi / 2)],
             [(0, 0), (1, 0), (1, 1), (0, 1)], (0, 0, -1))
        # rim: the wall thickness around the entrance
        rect("box/rim_top", "box_rim", [(0, -w / 2, -h / 2), (0, w / 2, -h / 2), (t, w / 2, -h / 2),
                                        (t, -w / 2, -h / 2)], [(0, 0), (1, 0), (1, 0.2), (0, 0.2)], (0, 0, 1))
        rect("box/rim_bottom", "box_rim", [(0, -w / 2, h / 2), (0, w / 2, h / 2), (t, w / 2, h / 2),
                                           (t, -w / 2, h / 2)], [(0, 0), (1, 0), (1, 0.2), (0, 0.2)], (0, 0, -1))
        rect("box/rim_left", "box_rim", [(0, -w / 2, -h / 2), (t, -w / 2, -h / 2), (t, -w / 2, h / 2),
                                         (0, -w / 2, h / 2)], [(0, 0), (0.2, 0), (0.2, 1), (0, 1)], (0, 1, 0))
        rect("box/rim_right", "box_rim", [(0, w / 2, -h / 2), (t, w / 2, -h / 2), (t, w / 2, h / 2),
                                          (0, w / 2, h / 2)], [(0, 0), (0.2, 0), (0.2, 1), (0, 1)], (0, -1, 0))
        # stand
        for cb in self.collision_boxes():
            if cb.part != "stand":
                continue
            lo_b = self.to_box(cb.center) - cb.half
            hi_b = self.to_box(cb.center) + cb.half
            x0, y0, z0 = lo_b
            x1, y1, z1 = hi_b
            sw, sd, sh = y1 - y0, x1 - x0, z1 - z0
            rect("stand/front", "stand", [(x0, y0, z0), (x0, y1, z0), (x0, y1, z1), (x0, y0, z1)],
                 [(0, 0), (sw, 0), (sw, sh), (0, sh)], (-1, 0, 0))
            rect("stand/back", "stand", [(x1, y1, z0), (x1, y0, z0), (x1, y0, z1), (x1, y1, z1)],
                 [(0, 0), (sw, 0), (sw, sh), (0, sh)], (1, 0, 0))
            rect("stand/left", "stand", [(x1, y0, z0), (x0, y0, z0), (x0, y0, z1), (x1, y0, z1)],
                 [(0, 0), (sd, 0), (sd, sh), (0, sh)], (0, -1, 0))
            rect("stand/right", "stand", [(x0, y1, z0), (x1, y1, z0), (x1, y1, z1), (x0, y1, z1)],
                 [(0, 0), (sd, 0), (sd, sh), (0, sh)], (0, 1, 0))
        quads += self._room_quads()
        return quads

    def _room_quads(self) -> list[Quad]:
        """Floor, ceiling and walls, each textured once (no repeats, so no seams)."""
        r = self.scenario.room
        x0, x1, hw, hr = r.x_min_m, r.x_max_m, r.half_width_m, r.height_m
        q = []
        sq = np.array([[0, 1, 2], [0, 2, 3]])
        uv = [(0, 0), (1, 0), (1, 1), (0, 1)]

        def add(name: str, mat: str, v: list, n: tuple) -> None:
            q.append(_make_quad(name, mat, np.array(v, float), np.array(uv, float), sq, np.array(n, float)))

        add("room/floor", "floor", [(x0, -hw, 0), (x1, -hw, 0), (x1, hw, 0), (x0, hw, 0)], (0, 0, -1))
        add("room/ceiling", "ceiling", [(x0, -hw, -hr), (x0, hw, -hr), (x1, hw, -hr), (x1, -hw, -hr)], (0, 0, 1))
        add("room/wall_far", "wall_front", [(x1, -hw, -hr), (x1, hw, -hr), (x1, hw, 0), (x1, -hw, 0)], (-1, 0, 0))
        add("room/wall_near", "wall_back", [(x0, hw, -hr), (x0, -hw, -hr), (x0, -hw, 0), (x0, hw, 0)], (1, 0, 0))
        add("room/wall_left", "wall_side", [(x0, -hw, -hr), (x1, -hw, -hr), (x1, -hw, 0), (x0, -hw, 0)], (0, 1, 0))
        add("room/wall_right", "wall_side", [(x1, hw, -hr), (x0, hw, -hr), (x0, hw, 0), (x1, hw, 0)], (0, -1, 0))
        return q

    def poster_quads(self, posters: dict[str, np.ndarray]) -> list[Quad]:
        """Distractor posters on the far and side walls, placed by the texture seed."""
        r = self.scenario.room
        rng = np.random.default_rng(np.random.SeedSequence([self.scenario.textures.seed, 0x9057]))
        sq = np.array([[0, 1, 2], [0, 2, 3]])
        out = []
        for k, (name, img) in enumerate(sorted(posters.items())):
            ph, pw = img.shape[:2]
            height = float(rng.uniform(0.3, 0.7))
            width = height * pw / ph
            zc = -float(rng.uniform(0.5 + height / 2, min(r.height_m - 0.2 - height / 2, 2.3)))
            off = 0.004 + 0.001 * k
            # not on the near wall (behind the start): from inside the box, 0.6-1 m behind the entrance,
            # nearly all of it is seen through the opening, where a poster would cut into the opening's edges
            wall = rng.choice(["far", "far", "left", "right"])
            if wall in ("far", "near"):
                yc = float(rng.uniform(-r.half_width_m + width / 2 + 0.2, r.half_width_m - width / 2 - 0.2))
                if wall == "far":
                    x = r.x_max_m - off
                    v = [(x, yc - width / 2, zc - height / 2), (x, yc + width / 2, zc - height / 2),
                         (x, yc + width / 2, zc + height / 2), (x, yc - width / 2, zc + height / 2)]
                    n = (-1, 0, 0)
                else:
                    x = r.x_min_m + off
                    v = [(x, yc + width / 2, zc - height / 2), (x, yc - width / 2, zc - height / 2),
                         (x, yc - width / 2, zc + height / 2), (x, yc + width / 2, zc + height / 2)]
                    n = (1, 0, 0)
            else:
                xc = float(rng.uniform(r.x_min_m + width / 2 + 0.3, r.x_max_m - width / 2 - 0.3))
                if wall == "left":
                    y = -r.half_width_m + off
                    v = [(xc - width / 2, y, zc - height / 2), (xc + width / 2, y, zc - height / 2),
                         (xc + width / 2, y, zc + height / 2), (xc - width / 2, y, zc + height / 2)]
                    n = (0, 1, 0)
                else:
                    y = r.half_width_m - off
                    v = [(xc + width / 2, y, zc - height / 2), (xc - width / 2, y, zc - height / 2),
                         (xc - width / 2, y, zc + height / 2), (xc + width / 2, y, zc + height / 2)]
                    n = (0, -1, 0)
            out.append(_make_quad(f"room/{name}", name, np.array(v, float),
                                  np.array([(0, 0), (1, 0), (1, 1), (0, 1)], float), sq, np.array(n, float)))
        return out


def _make_quad(name: str, material: str, v: np.ndarray, uv: np.ndarray, faces: np.ndarray,
               normal: np.ndarray) -> Quad:
    """A mesh with every triangle wound counter-clockwise seen from the ``normal`` side."""
    n = normal / np.linalg.norm(normal)
    f = []
    for a, b, c in faces:
        if np.dot(np.cross(v[b] - v[a], v[c] - v[a]), n) < 0:
            f.append((a, c, b))
        else:
            f.append((a, b, c))
    return Quad(name, material, v, uv, np.array(f, int), n)


# --------------------------------------------------------------------------------------------------
# MJCF


def _fmt(a) -> str:
    return " ".join(f"{float(x):.10g}" for x in np.ravel(a))


def _lights(scenario: Scenario) -> list[str]:
    """Directional lights from above (MuJoCo's classic renderer lights per vertex, so point lights on big
    quads would shade badly): a key light toward +x (lighting the box's front face and the room seen from
    the start), a fill light toward -x (lighting the near wall, seen through the opening from inside) and
    ``lights - 2`` more from random directions; directions, intensities and warmth jittered by the seed."""
    lc = scenario.lighting
    rng = np.random.default_rng(np.random.SeedSequence([lc.seed, 0x11C7]))
    n = lc.lights
    out = []
    weights = [0.55, 0.35] + [0.2] * max(0, n - 2)
    total = sum(weights[:n])
    for k in range(n):
        if k == 0:
            dx, dy = float(rng.uniform(0.5, 0.9)), float(rng.uniform(-0.3, 0.3))
        elif k == 1:
            dx, dy = float(rng.uniform(-0.9, -0.4)), float(rng.uniform(-0.4, 0.4))
        else:
            a = float(rng.uniform(0, 2 * math.pi))
            rr = float(rng.uniform(0.2, 0.9))
            dx, dy = rr * math.cos(a), rr * math.sin(a)
        dz = float(rng.uniform(0.6, 1.0))
        nrm = math.sqrt(dx * dx + dy * dy + dz * dz)
        warm = float(rng.uniform(0.0, 0.12))
        inten = 0.95 * lc.brightness * weights[k] / total * float(rng.uniform(0.85, 1.15))
        col = (inten, inten * (1 - warm * 0.4), inten * (1 - warm))
        out.append(f'<light name="light{k}" type="directional" dir="{dx / nrm:.4g} {dy / nrm:.4g} {dz / nrm:.4g}" '
                   f'castshadow="false" diffuse="{_fmt(col)}" specular="0 0 0" ambient="0 0 0"/>')
    return out


def build_mjcf(scenario: Scenario, layout: WorldLayout, textures: dict[str, np.ndarray]) -> str:
    """The MJCF text of the world (textures are declared flat and filled in after compiling)."""
    sc = scenario
    v = sc.vehicle
    cam = sc.camera
    quads = layout.visual_quads() + layout.poster_quads({k: t for k, t in textures.items()
                                                         if k.startswith("poster_")})
    k_in = sc.lighting.box_interior
    dim = {"box_inner_front", "box_inner_back", "box_inner_side", "box_inner_floor", "box_inner_lid"}
    assets = []
    for name, img in textures.items():
        h, w = img.shape[:2]
        assets.append(f'<texture name="tex_{name}" type="2d" builtin="flat" width="{w}" height="{h}" '
                      f'rgb1="1 1 1"/>')
        # The inside of the closed box is lit only through the entrance.  Without shadows, the room's lights
        # would light it through the walls by each face's orientation (the inner floor would outshine the
        # front face), so its materials take most of their brightness from emission and little from the
        # lights: brightness = texture x k x INTERIOR_DIFFUSE x (INTERIOR_EMISSION + ambient + sum n.l),
        # about k x (0.5 .. 0.8) of the texture; the cut edge around the entrance (the rim) likewise.
        # The light that gets in through the entrance scales with the room's lights, so the interior keeps
        # its ratio to the outside (lighting.box_interior) whatever the scenario's brightness.
        if name in dim or name == "box_rim":
            k = (k_in if name in dim else min(1.0, 0.8 * k_in + 0.1)) * INTERIOR_DIFFUSE * min(1.0, sc.lighting.brightness)
            emission = INTERIOR_EMISSION
        else:
            k, emission = 1.0, 0.0
        assets.append(f'<material name="{name}" texture="tex_{name}" texrepeat="1 1" rgba="{k:.4g} {k:.4g} '
                      f'{k:.4g} 1" emission="{emission:.4g}" specular="0" shininess="0" reflectance="0"/>')
    geoms = []
    for q in quads:
        mesh = f"mesh_{q.name.replace('/', '_')}"
        normals = np.tile(q.normal, (len(q.vertices), 1))
        assets.append(f'<mesh name="{mesh}" vertex="{_fmt(q.vertices)}" normal="{_fmt(normals)}" '
                      f'texcoord="{_fmt(q.uv)}" face="{" ".join(str(int(i)) for i in q.faces.ravel())}" '
                      f'inertia="shell"/>')
        geoms.append(f'<geom name="vis/{q.name}" type="mesh" mesh="{mesh}" material="{q.material}" '
                     f'contype="0" conaffinity="0" group="0"/>')
    # collision primitives (invisible, group 3)
    for cb in layout.collision_boxes():
        geoms.append(f'<geom name="{cb.name}" type="box" pos="{_fmt(cb.center)}" size="{_fmt(cb.half)}" '
                     f'euler="0 0 {cb.yaw:.9g}" group="3" rgba="1 0 0 0.3"/>')
    r = sc.room
    geoms.append('<geom name="room/floor" type="plane" size="0 0 1" zaxis="0 0 -1" group="3"/>')
    geoms.append(f'<geom name="room/ceiling" type="plane" pos="0 0 {-r.height_m:.6g}" size="0 0 1" '
                 f'zaxis="0 0 1" group="3"/>')
    geoms.append(f'<geom name="room/wall_far" type="plane" pos="{r.x_max_m:.6g} 0 0" size="0 0 1" '
                 f'zaxis="-1 0 0" group="3"/>')
    geoms.append(f'<geom name="room/wall_near" type="plane" pos="{r.x_min_m:.6g} 0 0" size="0 0 1" '
                 f'zaxis="1 0 0" group="3"/>')
    geoms.append(f'<geom name="room/wall_left" type="plane" pos="0 {-r.half_width_m:.6g} 0" size="0 0 1" '
                 f'zaxis="0 1 0" group="3"/>')
    geoms.append(f'<geom name="room/wall_right" type="plane" pos="0 {r.half_width_m:.6g} 0" size="0 0 1" '
                 f'zaxis="0 -1 0" group="3"/>')
    # the vehicle
    x, y, _ = sc.start.position_ned_m
    half = np.array([v.airframe.size_m / 2, v.airframe.size_m / 2, v.airframe.height_m / 2])
    qw, qz = math.cos(sc.start.yaw_rad / 2), math.sin(sc.start.yaw_rad / 2)
    rbc = body_from_camera(cam.tilt_rad)  # columns: camera x (right), y (down), z (forward) in body
    xy = np.concatenate([rbc[:, 0], -rbc[:, 1]])
    camattr = " ".join(f'{k}="{val}"' for k, val in _render.mujoco_camera_attributes(cam.model).items())
    extent = max(r.x_max_m - r.x_min_m, 2 * r.half_width_m, r.height_m)
    ctr = ((r.x_min_m + r.x_max_m) / 2, 0.0, -r.height_m / 2)
    lights = _lights(sc)
    amb = sc.lighting.ambient
    sensors = [f'<distance name="clearance/{cb.name}" geom1="{HULL_GEOM}" geom2="{cb.name}" '
               f'cutoff="{CLEARANCE_MARGIN_M}"/>' for cb in layout.collision_boxes()]
    return f"""<mujoco model="sitl-{sc.name}">
  <compiler angle="radian"/>
  <option timestep="{sc.physics.timestep_s!r}" gravity="0 0 9.81" integrator="Euler"/>
  <statistic extent="{extent:.6g}" center="{_fmt(ctr)}"/>
  <visual>
    <global offwidth="{max(cam.model.width, 64)}" offheight="{max(cam.model.height, 64)}"/>
    <quality shadowsize="0" offsamples="0"/>
    <headlight ambient="{amb:.4g} {amb:.4g} {amb:.4g}" diffuse="0 0 0" specular="0 0 0" active="1"/>
    <map znear="{0.01 / extent:.6g}" zfar="{40.0 / extent:.6g}"/>
  </visual>
  <default>
    <geom friction="0.6 0.005 0.0001" solref="0.01 1" solimp="0.95 0.99 0.001"/>
  </default>
  <asset>
    {chr(10).join('    ' + a for a in assets).lstrip()}
  </asset>
  <worldbody>
    {chr(10).join('    ' + ln for ln in lights).lstrip()}
    {chr(10).join('    ' + g for g in geoms).lstrip()}
    <body name="{VEHICLE_BODY}" pos="{x:.9g} {y:.9g} {-half[2]:.9g}" quat="{qw:.12g} 0 0 {qz:.12g}">
      <freejoint name="vehicle"/>
      <inertial pos="0 0 0" mass="{v.mass_kg!r}" diaginertia="{_fmt(v.inertia_kg_m2)}"/>
      <geom name="{HULL_GEOM}" type="box" size="{_fmt(half)}" group="4" mass="0" contype="1" conaffinity="1"
            rgba="0.2 0.2 0.2 1"/>
      <camera name="{CAMERA_NAME}" pos="{_fmt(cam.offset_m)}" xyaxes="{_fmt(xy)}" {camattr}/>
    </body>
  </worldbody>
  <sensor>
    {chr(10).join('    ' + ln for ln in sensors).lstrip()}
  </sensor>
</mujoco>
"""


# --------------------------------------------------------------------------------------------------
# Truth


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
        return _quat_to_R(self.quat_wxyz)


@dataclass
class Truth:
    """Ground truth for scoring, updated while the world steps.

    * ``collisions``: every contact episode (see :class:`Collision`);
    * ``clearance_m``: current hull-to-box/stand distance (exact below :data:`CLEARANCE_MARGIN_M`);
      ``min_clearance_m`` (+ time, surface): its minimum since the start (negative = penetration);
    * ``inside_box``: the vehicle centre is in the cavity; ``fully_inside``: the whole hull is;
      ``entered``: it has been fully inside; ``exited``/``passed_through``: after that it was fully out
      in front of the entrance again.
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

    @property
    def passed_through(self) -> bool:
        return self.entered and self.exited

    @property
    def collided(self) -> bool:
        return bool(self.collisions)


@dataclass(frozen=True)
class RenderedFrame:
    """A camera image (BGR uint8), its exposure time, sequence number and delivery time (sim seconds)."""

    image: np.ndarray
    time_s: float
    seq: int
    delivery_s: float


@dataclass(frozen=True)
class EntranceView:
    """The true projection of the entrance corners into the current camera."""

    side: str                    # "outside" | "inside"
    corners_px: np.ndarray       # 4 x 2, TL, TR, BR, BL (NaN where behind the camera)
    center_px: tuple[float, float] | None
    depth_m: float               # distance along the optical axis to the entrance centre
    in_front: bool               # all corners in front of the camera
    in_image: bool               # all corners inside the image


def _quat_to_R(q) -> np.ndarray:
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


# --------------------------------------------------------------------------------------------------
# The world


class World:
    """The simulated world for one scenario: MuJoCo model, the vehicle's flight software, camera, truth.

    Synchronous and lockstep: nothing moves unless :meth:`step` (one control period) or
    :meth:`run_until` is called.  Drivers (``vehicles.sim.SimVehicle``, the emulators) step it through
    :class:`sitl.runner.WorldRunner` (lockstep or paced to the wall clock); tests may use it directly:

    >>> w = World(scenario)            # doctest: +SKIP
    >>> w.takeoff(); w.run_until(lambda: w.autopilot.done, timeout_s=10)
    >>> w.command_velocity(0.3, 0, 0, 0); w.run_for(2.0)
    >>> w.truth.min_clearance_m, w.truth.collisions, w.pose()

    ``render=False`` makes a physics-only world (no GL context is ever created).
    """

    def __init__(self, scenario: Scenario, *, render: bool = True, frame_buffer: int = 16,
                 trace_every: int = 25) -> None:
        self.scenario = scenario
        self.layout = WorldLayout(scenario)
        sc = scenario
        self.textures = world_textures(sc.textures.seed, sc.textures.print_density, sc.textures.distractors,
                                       (sc.box.width_m, sc.box.height_m),
                                       (sc.window.width_m, sc.window.height_m))
        self.xml = build_mjcf(sc, self.layout, self.textures)
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self._fill_textures()
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.dt = m.opt.timestep
        self.decimation = sc.physics.control_decimation
        self.control_dt = self.dt * self.decimation
        self.body_id = m.body(VEHICLE_BODY).id
        self.hull_id = m.geom(HULL_GEOM).id
        self.camera_id = m.camera(CAMERA_NAME).id
        # geom categories: 0 other/visual, 1 box, 2 stand, 3 room floor, 4 room wall/ceiling
        self._kind = np.zeros(m.ngeom, np.int8)
        self._names = [m.geom(i).name for i in range(m.ngeom)]
        for i, n in enumerate(self._names):
            if n.startswith("box/"):
                self._kind[i] = 1
            elif n == "stand":
                self._kind[i] = 2
            elif n == "room/floor":
                self._kind[i] = 3
            elif n.startswith("room/"):
                self._kind[i] = 4
        self._kind_list = self._kind.tolist()
        # random streams (independent, so rendering never changes the physics)
        ss = np.random.SeedSequence([int(sc.seed), 0x51D])
        s_gust, s_odo, s_turb, s_sensor, s_frames, s_height = ss.spawn(6)
        self.gusts = Gusts(sc.wind, np.random.default_rng(s_gust))
        self.odometry = Odometry(sc.odometry, np.random.default_rng(s_odo))
        self._turb_rng = np.random.default_rng(s_turb)
        self._turb = [0.0, 0.0, 0.0]
        self._turb_buf: list = []
        self._sensor_rng = np.random.default_rng(s_sensor)
        self._frames_rng = np.random.default_rng(s_frames)
        self._height_rng = np.random.default_rng(s_height)
        self._height_buf: list = []
        self.height_measured_m = math.inf
        self.inner = InnerLoop(sc.vehicle, self.control_dt)
        self.autopilot = Autopilot(sc.vehicle, self.odometry)
        # rays for the proximity effects and the range sensor: down, up, +x_b, -x_b, +y_b, -y_b
        ax, ay = self.layout.R[:, 0], self.layout.R[:, 1]
        self._ray_dirs = np.concatenate([[0, 0, 1.0], [0, 0, -1.0], ax, -ax, ay, -ay]).astype(np.float64)
        self._ray_h = [(float(ax[0]), float(ax[1])), (float(-ax[0]), float(-ax[1])),
                       (float(ay[0]), float(ay[1])), (float(-ay[0]), float(-ay[1]))]
        self._ray_pnt = np.zeros(3)
        self._ray_geom = np.zeros(6, np.int32)
        self._ray_dist = np.zeros(6)
        self._ray_group = np.array([0, 0, 0, 1, 0, 0], np.uint8)
        self.aero_state = aero.AeroEffects()
        self._rays = [math.inf] * 6
        self._clear_surface = ""
        self._v_start = (0.0, 0.0, 0.0)
        self.range_down_m = math.inf
        self.wind_ned_m_s = (0.0, 0.0, 0.0)
        # truth
        self.truth = Truth()
        self._touching: set[int] = set()
        self._last_touch: dict[int, float] = {}
        lo, hi = self.layout.cavity_bounds()
        self._cav_lo, self._cav_hi = tuple(lo.tolist()), tuple(hi.tolist())
        self._half = (sc.vehicle.airframe.size_m / 2, sc.vehicle.airframe.size_m / 2,
                      sc.vehicle.airframe.height_m / 2)
        self._box_aabb = self._box_bounds()
        self._aabb_f = (tuple(self._box_aabb[0].tolist()), tuple(self._box_aabb[1].tolist()))
        self._origin = tuple(self.layout.origin.tolist())
        self._cs = (math.cos(self.layout.yaw), math.sin(self.layout.yaw))
        self._hull_r = math.sqrt(sum(h * h for h in self._half))
        self._sens_names = [m.sensor(i).name.split("/", 1)[1] for i in range(m.nsensor)]
        self._nsens = m.nsensor
        self.trace: list[tuple[float, float, float, float, float]] = []
        self._trace_every = max(0, int(trace_every))
        self._n_control = 0
        self.flight_time_s = 0.0
        # camera
        self.render_enabled = bool(render)
        self.streaming = False
        self._renderer: _render.CameraRenderer | None = None
        self._sensor = _render.SensorModel(sc.camera, self._sensor_rng)
        self._frame_period = 1.0 / sc.camera.fps
        self._next_exposure = 0.0
        self._exposures = 0
        self._last_delivery = -math.inf
        # frames in flight (exposed, not yet delivered): room for the whole latency plus ``frame_buffer``
        in_flight = int(math.ceil(sc.camera.fps * (sc.camera.latency_s + sc.camera.latency_jitter_s))) + 1
        self.pending: collections.deque[RenderedFrame] = collections.deque(
            maxlen=in_flight + max(1, int(frame_buffer)))
        self.frames_rendered = 0
        self.frames_dropped = 0
        self.render_time_s = 0.0
        self.closed = False
        self.on_exposure: Callable[[float], None] | None = None
        # initial state
        mujoco.mj_forward(m, self.data)
        p = self.pose()
        self.odometry.reset(p.yaw_rad)
        self._cast_rays(p)
        self.height_measured_m = self.range_down_m

    # -- construction helpers ---------------------------------------------------------------------------
    def _fill_textures(self) -> None:
        m = self.model
        for name, img in self.textures.items():
            tid = m.texture(f"tex_{name}").id
            adr, h, w, c = m.tex_adr[tid], m.tex_height[tid], m.tex_width[tid], m.tex_nchannel[tid]
            if (h, w) != img.shape[:2] or c != 3:
                raise RuntimeError(f"texture {name}: model has {w}x{h}x{c}, image {img.shape}")
            m.tex_data[adr:adr + h * w * 3] = np.ascontiguousarray(img).reshape(-1)

    def _box_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Box-frame AABB of the box and stand together."""
        lay = self.layout
        lo = np.array([0.0, -lay.W / 2, -lay.H / 2])
        hi = np.array([lay.D, lay.W / 2, lay.H / 2 if not self.scenario.box.stand else lay.entrance_height_m])
        return lo, hi

    # -- state ------------------------------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        return float(self.data.time)

    def pose(self) -> TruePose:
        """The vehicle's true pose (world NED, body FRD)."""
        d = self.data
        x, y, z, qw, qx, qy, qz = d.qpos[:7].tolist()
        vx, vy, vz, p, q, r = d.qvel[:6].tolist()
        R = _quat_to_R((qw, qx, qy, qz))
        yaw = math.atan2(R[1, 0], R[0, 0])
        pitch = -math.asin(max(-1.0, min(1.0, R[2, 0])))
        roll = math.atan2(R[2, 1], R[2, 2])
        return TruePose(float(d.time), (x, y, z), (qw, qx, qy, qz), roll, pitch, yaw, (vx, vy, vz), (p, q, r))

    def camera_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """True camera pose: (R_world_from_camera 3 x 3 with OpenCV camera axes, position NED)."""
        p = self.pose()
        Rwb = p.R
        cam = self.scenario.camera
        Rwc = Rwb @ body_from_camera(cam.tilt_rad)
        pos = np.asarray(p.position_ned_m) + Rwb @ np.asarray(cam.offset_m, float)
        return Rwc, pos

    def project(self, points_ned: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project world points into the current true camera: (N x 2 pixels, N depths along the axis).

        Pinhole ``CameraModel.project``; with lens distortion (``CameraModel.dist``) OpenCV's
        ``projectPoints`` with the same coefficients the renderer distorts with.  NaN behind the camera.
        """
        Rwc, c = self.camera_pose()
        pc = (np.asarray(points_ned, float).reshape(-1, 3) - c) @ Rwc
        z = pc[:, 2]
        uv = np.full((len(pc), 2), np.nan)
        ok = z > 1e-6
        if np.any(ok):
            cam = self.scenario.camera.model
            if cam.dist and any(abs(k) > 0 for k in cam.dist):
                import cv2

                pts, _ = cv2.projectPoints(pc[ok].reshape(-1, 1, 3), np.zeros(3), np.zeros(3), cam.K,
                                           cam.dist_coeffs)
                uv[ok] = pts.reshape(-1, 2)
            else:
                uv[ok] = cam.project(pc[ok])
        return uv, z

    def project_entrance(self, side: str | None = None, plane: str = "near") -> EntranceView:
        """The entrance corners in the current camera, for the side the camera is on (or ``side``); see
        :meth:`WorldLayout.entrance_corners` for ``plane``."""
        Rwc, c = self.camera_pose()
        if side is None:
            side = "inside" if self.layout.to_box(c)[0] > self.layout.t / 2 else "outside"
        corners = self.layout.entrance_corners(side, plane)
        uv, z = self.project(corners)
        ctr = self.layout.entrance_center if side == "outside" else \
            self.layout.to_world(np.array([self.layout.t, 0.0, 0.0]))
        cuv, cz = self.project(ctr[None, :])
        m = self.scenario.camera.model
        in_front = bool(np.all(z > 1e-6))
        in_image = in_front and bool(np.all((uv[:, 0] >= 0) & (uv[:, 0] <= m.width - 1)
                                            & (uv[:, 1] >= 0) & (uv[:, 1] <= m.height - 1)))
        center = None if not cz[0] > 1e-6 else (float(cuv[0, 0]), float(cuv[0, 1]))
        return EntranceView(side, uv, center, float(cz[0]), in_front, in_image)

    def set_pose(self, position_ned_m, yaw_rad: float, roll_rad: float = 0.0, pitch_rad: float = 0.0,
                 velocity_ned_m_s=(0.0, 0.0, 0.0)) -> None:
        """Teleport the vehicle (true pose; rates zeroed).  For tests and for rendering the camera from a pose
        reported by an external autopilot (``render_frame`` afterwards).  Odometry is not changed."""
        d = self.data
        cr, sr = math.cos(roll_rad / 2), math.sin(roll_rad / 2)
        cp, sp = math.cos(pitch_rad / 2), math.sin(pitch_rad / 2)
        cy, sy = math.cos(yaw_rad / 2), math.sin(yaw_rad / 2)
        q = (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
             cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)  # ZYX (yaw, pitch, roll)
        d.qpos[0:3] = position_ned_m
        d.qpos[3:7] = q
        d.qvel[0:3] = velocity_ned_m_s
        d.qvel[3:6] = 0.0
        mujoco.mj_forward(self.model, d)
        self._cast_rays(self.pose())
        self.height_measured_m = self.range_down_m

    # -- commands (to the flight software) ---------------------------------------------------------------
    def takeoff(self, height_m: float | None = None) -> None:
        """Start a take-off to ``height_m`` above the surface below (default: the scenario's)."""
        h = self.scenario.start.height_m if height_m is None else float(height_m)
        self.inner.reset()
        self.autopilot.takeoff(max(0.05, h - self.range_down_m))

    def command_velocity(self, forward: float, right: float, down: float, yaw_rate: float,
                         timeout_s: float = 0.5) -> None:
        self.autopilot.velocity((forward, right, down, yaw_rate), self.time_s, timeout_s)

    def hold(self) -> None:
        self.autopilot.hold()

    def move(self, forward: float, right: float, down: float, speed: float) -> None:
        self.autopilot.move(forward, right, down, speed)

    def turn(self, yaw: float, rate: float) -> None:
        self.autopilot.turn(yaw, rate)

    def land(self) -> None:
        self.autopilot.land()

    def estop(self) -> None:
        self.autopilot.estop()
        self.inner.reset()

    # -- stepping -----------------------------------------------------------------------------------------
    def run_for(self, duration_s: float) -> None:
        self.run_until_time(self.time_s + duration_s)

    def run_until_time(self, t_end: float) -> None:
        while self.time_s < t_end - 1e-9:
            self.step()

    def run_until(self, predicate: Callable[[], bool], timeout_s: float) -> bool:
        """Step until ``predicate()`` is true (checked after every control period) or ``timeout_s`` passes."""
        t_end = self.time_s + timeout_s
        while not predicate():
            if self.time_s >= t_end - 1e-9:
                return False
            self.step()
        return True

    def _cast_rays(self, pose: TruePose) -> None:
        v = self.scenario.vehicle
        R = pose.R
        ph = v.prop_height_m
        px, py, pz = pose.position_ned_m
        self._ray_pnt[0] = px - R[0, 2] * ph
        self._ray_pnt[1] = py - R[1, 2] * ph
        self._ray_pnt[2] = pz - R[2, 2] * ph
        mujoco.mj_multiRay(self.model, self.data, self._ray_pnt, self._ray_dirs, self._ray_group, True,
                           self.body_id, self._ray_geom, self._ray_dist, None, 6, 20.0)
        dist = self._ray_dist.tolist()
        dist = [dd if dd >= 0 else math.inf for dd in dist]
        self._rays = dist
        self.range_down_m = dist[0] - ph

    def _aero(self, R: list[list[float]], yaw: float) -> tuple[float, float, float, float]:
        """Thrust ratio and wall suction force (world) from the last ray distances."""
        sc = self.scenario
        a, v = sc.aero, sc.vehicle
        rad = v.prop_radius_m
        d = self._rays
        g = aero.ground_effect_ratio(d[0], rad) if a.ground_effect else 1.0
        c = aero.ceiling_effect_ratio(d[1], rad) if a.ceiling_effect else 1.0
        ratio = g * c
        fx = fy = 0.0
        vert = 1.0
        walls = (math.inf, math.inf, math.inf, math.inf)
        if a.wall_effect:
            # largest projection of a rotor centre (+-a, +-a in the body) on each horizontal ray direction
            ro = v.rotor_offset_m
            wl = []
            for k, (ux, uy) in enumerate(self._ray_h):
                best = ro * (abs(R[0][0] * ux + R[1][0] * uy) + abs(R[0][1] * ux + R[1][1] * uy))
                wl.append(d[2 + k] - best)
            walls = (wl[0], wl[1], wl[2], wl[3])
            for k, (ux, uy) in enumerate(self._ray_h):
                f = aero.wall_force_ratio(wl[k], rad, a.wall_force_ratio, a.wall_exponent, a.wall_cutoff_radii)
                if f > 0.0:
                    fx += f * ux
                    fy += f * uy
            vert = aero.vertex_thrust_ratio(min(wl[0], wl[1]), min(wl[2], wl[3]), d[0], rad,
                                            a.vertex_thrust_ratio)
            ratio *= vert
        self.aero_state = aero.AeroEffects(ratio, g, c, vert, (fx, fy, 0.0), d[0], d[1], walls)
        return ratio, fx, fy, vert

    def step(self) -> None:
        """One control period: sensors, flight software, forces, then ``control_decimation`` physics steps."""
        if self.closed:
            raise RuntimeError("the world is closed")
        m, d = self.model, self.data
        sc = self.scenario
        v = sc.vehicle
        dtc = self.control_dt
        x, y, z, qw, qx, qy, qz = d.qpos[:7].tolist()
        vx, vy, vz, wp, wq, wr = d.qvel[:6].tolist()
        # rotation body -> world
        r00 = 1 - 2 * (qy * qy + qz * qz)
        r01 = 2 * (qx * qy - qw * qz)
        r02 = 2 * (qx * qz + qw * qy)
        r10 = 2 * (qx * qy + qw * qz)
        r11 = 1 - 2 * (qx * qx + qz * qz)
        r12 = 2 * (qy * qz - qw * qx)
        r20 = 2 * (qx * qz - qw * qy)
        r21 = 2 * (qy * qz + qw * qx)
        r22 = 1 - 2 * (qx * qx + qy * qy)
        yaw = math.atan2(r10, r00)
        pitch = -math.asin(max(-1.0, min(1.0, r20)))
        roll = math.atan2(r21, r22)
        ap = self.autopilot
        on = ap.motors_on
        t = float(d.time)
        # sensors
        self.odometry.update((vx, vy, vz), yaw, dtc, moving=on)
        ph = v.prop_height_m
        self._ray_pnt[0] = x - r02 * ph
        self._ray_pnt[1] = y - r12 * ph
        self._ray_pnt[2] = z - r22 * ph
        mujoco.mj_multiRay(m, d, self._ray_pnt, self._ray_dirs, self._ray_group, True, self.body_id,
                           self._ray_geom, self._ray_dist, None, 6, 20.0)
        rays = self._ray_dist.tolist()
        self._rays = [dd if dd >= 0 else math.inf for dd in rays]
        self.range_down_m = self._rays[0] - ph
        if not self._height_buf:
            self._height_buf = self._height_rng.standard_normal(1024).tolist()
        self.height_measured_m = self.range_down_m + sc.odometry.height_noise_std_m * self._height_buf.pop()
        # body yaw rate about world down (for turn completion)
        yaw_rate = (r20 * wp + r21 * wq + r22 * wr)
        fx = fy = fz = tx = ty = tz = 0.0
        wind = self.gusts.step(dtc)
        self.wind_ned_m_s = wind
        if on:
            sp = ap.setpoint(t, self.range_down_m, vz, yaw_rate)
            Rl = ((r00, r01, r02), (r10, r11, r12), (r20, r21, r22))
            ratio, wfx, wfy, _ = self._aero(Rl, yaw)
            thrust, tau = self.inner.update(sp, self.odometry.velocity_body, roll, pitch, (wp, wq, wr))
            T = thrust * ratio
            fx = -r02 * T + wfx * T
            fy = -r12 * T + wfy * T
            fz = -r22 * T
            tx = r00 * tau[0] + r01 * tau[1] + r02 * tau[2]
            ty = r10 * tau[0] + r11 * tau[1] + r12 * tau[2]
            tz = r20 * tau[0] + r21 * tau[1] + r22 * tau[2]
            self.flight_time_s += dtc
        else:
            self.aero_state = aero.AeroEffects(prop_height_m=self._rays[0], ceiling_distance_m=self._rays[1])
            if ap.mode is not Mode.OFF and ap.mode is not Mode.ESTOP:
                ap.mode = Mode.OFF
        # drag relative to the air (always: also when falling)
        cd, cv = v.drag_n_per_m_s, v.vertical_drag_n_per_m_s
        # The closed box shelters its inside from the room's wind; there the recirculation below acts.
        inside = self._update_inside(x, y, z, ((r00, r01, r02), (r10, r11, r12), (r20, r21, r22)), t)
        if inside:
            wind = (0.0, 0.0, 0.0)
        fx -= cd * (vx - wind[0])
        fy -= cd * (vy - wind[1])
        fz -= cv * (vz - wind[2])
        # recirculation inside the box
        a = sc.aero
        if a.box_turbulence and inside and on and a.turbulence_force_ratio > 0:
            if not self._turb_buf:
                self._turb_buf = self._turb_rng.standard_normal((512, 3)).tolist()
            zz = self._turb_buf.pop()
            s = a.turbulence_force_ratio * v.mass_kg * 9.81
            tau_t = a.turbulence_time_constant_s
            self._turb = [ou_step(self._turb[i], dtc, tau_t, s, zz[i]) for i in range(3)]
            fx += self._turb[0]
            fy += self._turb[1]
            fz += 0.5 * self._turb[2]
        xf = d.xfrc_applied
        xf[self.body_id, 0] = fx
        xf[self.body_id, 1] = fy
        xf[self.body_id, 2] = fz
        xf[self.body_id, 3] = tx
        xf[self.body_id, 4] = ty
        xf[self.body_id, 5] = tz
        best = math.inf
        nsens = self._nsens
        self._v_start = (vx, vy, vz)
        for _ in range(self.decimation):
            mujoco.mj_step(m, d)
            if nsens:
                sd = d.sensordata[:nsens].tolist()
                mn = min(sd)
                if mn < best:
                    best = mn
                    self._clear_surface = self._sens_names[sd.index(mn)]
            if d.ncon:
                self._scan_contacts()
            elif self._touching:
                tn = float(d.time)
                self._touching = {g for g in self._touching if tn - self._last_touch[g] <= COLLISION_GAP_S}
            if d.time >= self._next_exposure - 1e-9:
                self._expose()
        # clearance
        if best >= CLEARANCE_MARGIN_M:
            best = self._approx_clearance(x, y, z)
            self._clear_surface = ""
        tr = self.truth
        tr.clearance_m = best
        if best < tr.min_clearance_m:
            tr.min_clearance_m = best
            tr.min_clearance_time_s = float(d.time)
            tr.min_clearance_surface = self._clear_surface
        self._n_control += 1
        if self._trace_every and self._n_control % self._trace_every == 0:
            self.trace.append((float(d.time), x, y, z, yaw))

    def _scan_contacts(self) -> None:
        d = self.data
        n = d.ncon
        con = d.contact
        geoms = con.geom[:n].tolist()
        dists = con.dist[:n].tolist()
        hull = self.hull_id
        kind = self._kind_list
        touching = set()
        airborne = self.autopilot.airborne
        for g1, g2 in geoms:
            if g1 == hull:
                other = g2
            elif g2 == hull:
                other = g1
            else:
                continue
            k = kind[other]
            if k == 3 and not airborne:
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
                k = self._kind_list[other]
                part = "box" if k == 1 else "stand" if k == 2 else "room"
                pt = tuple(float(v) for v in d.contact.pos[i])
                self.truth.collisions.append(Collision(float(d.time), self._names[other], part,
                                                       pt, tuple(pos), speed, float(-dist)))  # type: ignore[arg-type]

    def _approx_clearance(self, x: float, y: float, z: float) -> float:
        """Conservative distance from the hull to the box+stand bounding box (used beyond the sensor cutoff)."""
        ox, oy, oz = self._origin
        c, s = self._cs
        dx, dy = x - ox, y - oy
        bx, by, bz = c * dx + s * dy, -s * dx + c * dy, z - oz
        (lx, ly, lz), (hx, hy, hz) = self._aabb_f
        ex = lx - bx if bx < lx else bx - hx if bx > hx else 0.0
        ey = ly - by if by < ly else by - hy if by > hy else 0.0
        ez = lz - bz if bz < lz else bz - hz if bz > hz else 0.0
        return max(math.sqrt(ex * ex + ey * ey + ez * ez) - self._hull_r, CLEARANCE_MARGIN_M)

    def _update_inside(self, x: float, y: float, z: float, R: tuple, t: float) -> bool:
        ox, oy, oz = self._origin
        c, s = self._cs
        dx, dy, dz = x - ox, y - oy, z - oz
        bx, by, bz = c * dx + s * dy, -s * dx + c * dy, dz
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
        return inside

    # -- camera ---------------------------------------------------------------------------------------
    def _expose(self) -> None:
        t = float(self.data.time)
        self._exposures += 1
        self._next_exposure = self._exposures * self._frame_period
        seq = self._exposures - 1
        cam = self.scenario.camera
        if self.on_exposure is not None:
            self.on_exposure(t)
        if not (self.streaming and self.render_enabled):
            return
        if cam.drop_prob > 0 and self._frames_rng.random() < cam.drop_prob:
            self.frames_dropped += 1
            return
        jitter = float(self._frames_rng.uniform(0.0, cam.latency_jitter_s)) if cam.latency_jitter_s > 0 else 0.0
        bgr = self.render_frame(t)
        delivery = max(t + cam.latency_s + jitter, self._last_delivery)
        self._last_delivery = delivery
        self.pending.append(RenderedFrame(bgr, t, seq, delivery))

    def _flow_px_s(self) -> tuple[float, float]:
        """Image motion (u, v) px/s at the image centre from the camera's rotation and translation."""
        d = self.data
        cam = self.scenario.camera
        rbc = body_from_camera(cam.tilt_rad)  # camera -> body
        w_c = rbc.T @ d.qvel[3:6]
        p = self.pose()
        v_c = (p.R @ rbc).T @ d.qvel[0:3]
        depth = 1.5
        mdl = cam.model
        return (mdl.fx * (-w_c[1] - v_c[0] / depth), mdl.fy * (w_c[0] - v_c[1] / depth))

    def render_clean(self) -> np.ndarray:
        """Render the camera now, RGB, without the sensor model (for tests and ground truth)."""
        import time as _time

        if not self.render_enabled:
            raise RuntimeError("this world was built with render=False")
        if self._renderer is None:
            cm = self.scenario.camera.model
            self._renderer = _render.CameraRenderer(self.model, CAMERA_NAME, cm.width, cm.height)
        m, d = self.model, self.data
        mujoco.mj_kinematics(m, d)
        mujoco.mj_camlight(m, d)
        t0 = _time.perf_counter()
        img = self._renderer.render(d)
        self.render_time_s += _time.perf_counter() - t0
        self.frames_rendered += 1
        return img

    def render_frame(self, t: float | None = None) -> np.ndarray:
        """Render the camera now and apply the sensor model: the BGR image the camera would deliver."""
        rgb = self.render_clean()
        return self._sensor.apply(rgb, self.time_s if t is None else t, self._flow_px_s())

    def pop_delivered(self, now: float | None = None) -> list[RenderedFrame]:
        """Frames whose delivery time has come (oldest first), removed from :attr:`pending`."""
        t = self.time_s if now is None else now
        out = []
        while self.pending and self.pending[0].delivery_s <= t + 1e-9:
            out.append(self.pending.popleft())
        return out

    def next_delivery_s(self) -> float:
        """When the next frame will be delivered if streaming (pending one, else next exposure + latency)."""
        if self.pending:
            return self.pending[0].delivery_s
        return self._next_exposure + self.scenario.camera.latency_s

    # -- life cycle -------------------------------------------------------------------------------------
    def release_renderer(self) -> None:
        """Free the renderer's GL context (from the thread that rendered last); the next render makes a
        new one in the thread that asks for it."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def close(self) -> None:
        """Free the renderer (GL context); the world cannot step afterwards.  Safe to call twice."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self.closed = True

    def __enter__(self) -> "World":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
