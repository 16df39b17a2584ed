"""The world's geometry: the box on its stand in the room, in world NED, from a scenario.

:class:`WorldLayout` places the box (box frame: origin at the entrance centre on the outer front plane,
x_b into the box along its heading, y_b right, z_b down), converts between box and world frames, gives the
entrance corners as seen from either side, the collision primitives (:class:`CollisionBox`), the cavity,
and the textured visual meshes (:class:`Quad`) of box, stand, room and posters.  :func:`quat_rows` and
:func:`euler_from_rows` are the body-to-world rotation of a MuJoCo quaternion in plain floats (the world
steps at 250 Hz and avoids small numpy arrays).  No MuJoCo here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.geometry import rot_z
from companion.errors import InvalidArgument
from sitl.scenarios import Scenario

__all__ = ["CollisionBox", "Quad", "WorldLayout", "euler_from_rows", "quat_matrix", "quat_rows"]

Rows = tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]


def quat_rows(qw: float, qx: float, qy: float, qz: float) -> Rows:
    """The rotation matrix of a unit quaternion (w, x, y, z), as three rows of plain floats."""
    return ((1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qw * qz), 2 * (qx * qz + qw * qy)),
            (2 * (qx * qy + qw * qz), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qw * qx)),
            (2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx), 1 - 2 * (qx * qx + qy * qy)))


def quat_matrix(q) -> np.ndarray:
    """The rotation matrix of a unit quaternion (w, x, y, z) as a 3 x 3 array."""
    return np.array(quat_rows(*q))


def euler_from_rows(R: Rows) -> tuple[float, float, float]:
    """(roll, pitch, yaw) of a body-to-world rotation, ZYX convention (NED yaw clockwise-positive)."""
    yaw = math.atan2(R[1][0], R[0][0])
    pitch = -math.asin(max(-1.0, min(1.0, R[2][0])))
    roll = math.atan2(R[2][1], R[2][2])
    return roll, pitch, yaw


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
        self._origin = tuple(self.origin.tolist())
        self.yaw_cs = (math.cos(self.yaw), math.sin(self.yaw))  # plain floats for box_xyz

    # -- frames -------------------------------------------------------------------------------------
    def to_world(self, p_box: np.ndarray) -> np.ndarray:
        """Box-frame points (N x 3 or 3) to world NED."""
        p = np.asarray(p_box, dtype=np.float64)
        return p @ self.R.T + self.origin

    def to_box(self, p_world: np.ndarray) -> np.ndarray:
        """World NED points (N x 3 or 3) to the box frame (:meth:`box_xyz` for one point in plain floats)."""
        p = np.asarray(p_world, dtype=np.float64)
        return (p - self.origin) @ self.R

    def box_xyz(self, x: float, y: float, z: float) -> tuple[float, float, float]:
        """One world point to the box frame in plain floats (the per-step truth uses it)."""
        ox, oy, oz = self._origin
        c, s = self.yaw_cs
        dx, dy, dz = x - ox, y - oy, z - oz
        return c * dx + s * dy, -s * dx + c * dy, dz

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
            raise InvalidArgument("side must be 'outside' or 'inside'")
        if plane not in ("near", "far"):
            raise InvalidArgument("plane must be 'near' or 'far'")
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
