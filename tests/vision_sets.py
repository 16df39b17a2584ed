"""Image sets with exact ground truth for the vision's acceptance figures (issue 9).

Two sources, each a pure function of its seeds:

* the synthetic warper, broadened (:mod:`sitl.broad`);
* the MuJoCo SITL world (``World.set_pose`` / ``render_clean``, the true corners from
  ``project_entrance``), with the scenario's lighting and textures drawn over the broadened ranges
  (interior lit 0.3-1 x the room, plain interiors, entrance-aspect decoys where the world supports them)
  and the sensor conditions of :func:`sitl.broad.broad_degrade` applied to the clean render.

Frames: ``part1`` (the whole entrance in view, 1.0-2.6 m, +-15 deg off its axis), ``empty`` (no
entrance in view: room walls with posters and decoys), ``part2`` (from inside, 0.55-1.0 m from the exit,
part of the opening often out of frame) with the reference each Part 2 frame is located against, and
Part 2 flights (:func:`flight_part2_set`: consecutive frames after the half turn, no reference given).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import cv2
import numpy as np

from companion.config import PAPER_CAMERA
from sitl import broad as B
from companion.vision import quad as Q
from sitl import synthetic as S


@dataclass
class Frame:
    """One frame with its truth; ``ref`` is the Part 2 reference (image, corners) it goes with."""

    kind: str                      # "part1" | "empty" | "part2"
    source: str                    # "synthetic" | "sitl"
    seed: int
    image: np.ndarray
    corners_px: np.ndarray | None = None
    center_px: tuple[float, float] | None = None
    depth_m: float | None = None
    ref: tuple[np.ndarray, np.ndarray] | None = None
    group: int = 0                 # frames sharing a reference (one world)

    @property
    def partial(self) -> bool:
        c = self.corners_px
        return c is not None and not bool(np.all((c[:, 0] >= 0) & (c[:, 0] <= 479) & (c[:, 1] >= 0)
                                                 & (c[:, 1] <= 359)))


# ------------------------------------------------------------------------------------------------
# synthetic

def synthetic_set(kind: str, n: int, base: int) -> list[Frame]:
    """``n`` synthetic frames of ``kind`` from seeds ``base`` ... (Part 2: worlds of 10 views)."""
    out: list[Frame] = []
    if kind == "part2":
        per = 10
        for g in range((n + per - 1) // per):
            ref, items = B.part2_items(base + g, per)
            for it in items[: n - len(out)]:
                s = it.scene
                out.append(Frame("part2", "synthetic", it.seed, s.image, s.corners_px, s.center_px, s.depth_m,
                                 (ref.image, ref.corners_px), group=base + g))
        return out
    make = B.part1_item if kind == "part1" else B.empty_item
    for i in range(n):
        s = make(base + i).scene
        out.append(Frame(kind, "synthetic", base + i, s.image, s.corners_px, s.center_px, s.depth_m))
    return out


# ------------------------------------------------------------------------------------------------
# SITL

def broad_scenario(seed: int):
    """A random scenario with the vision's conditions broadened (see the module doc)."""
    from sitl import scenarios as SC

    sc = SC.random_scenarios(1, seed)[0]
    rng = np.random.default_rng([seed, 0x51])
    light = dataclasses.replace(sc.lighting, box_interior=round(float(rng.uniform(0.3, 1.0)), 3),
                                brightness=round(float(rng.uniform(0.6, 1.3)), 3))
    tex = sc.textures
    extra = {}
    fields = {f.name for f in dataclasses.fields(tex)}
    if "interior" in fields:
        extra["interior"] = "plain" if rng.random() < 0.5 else "printed"
    if "decoys" in fields:
        extra["decoys"] = int(rng.integers(1, 5))
    tex = dataclasses.replace(tex, distractors=int(rng.integers(2, 8)), **extra)
    return dataclasses.replace(sc, lighting=light, textures=tex)


def _render(w, rng: np.random.Generator) -> np.ndarray:
    bgr = cv2.cvtColor(w.render_clean(), cv2.COLOR_RGB2BGR)
    return S._degrade(bgr.astype(np.float32), B.broad_degrade(rng), rng)


def _truth(w, side: str):
    ev = w.project_entrance(side=side)
    c = np.asarray(ev.corners_px, float)
    return ev, c


def flight_part2_set(n_worlds: int, per_world: int, base: int, beyond: str = "lighter") -> list[Frame]:
    """Part 2 as a flight sees it after the half turn, with no reference given: ``per_world`` consecutive
    frames in each of ``n_worlds`` broadened inside worlds (:func:`sitl.broad.inside_world`, ``beyond``
    as there), from 0.53-0.65 m backing to 0.75-0.9 m while an odometry offset of up to a quarter of the
    frame is corrected (the first frames often partial), with a little wander; one sensor per flight."""
    out: list[Frame] = []
    cam = PAPER_CAMERA
    for g in range(n_worlds):
        seed = base + g
        world = B.inside_world(seed, beyond=beyond)
        rng = np.random.default_rng([seed, 6])
        deg = B.broad_degrade(rng)
        d0, d1 = float(rng.uniform(0.53, 0.65)), float(rng.uniform(0.75, 0.9))
        off = rng.uniform(-0.25, 0.25, 2) * (cam.width, cam.height)
        ph = rng.uniform(0, 2 * math.pi, 4)
        for i in range(per_world):
            s = i / max(1, per_world - 1)
            pose = S.ViewPose(distance_m=d0 + (d1 - d0) * min(1.0, 2.0 * s) + 0.01 * math.sin(9 * s + ph[0]),
                              yaw_deg=4.0 * math.sin(5 * s + ph[1]), pitch_deg=2.0 * math.sin(7 * s + ph[2]),
                              roll_deg=2.0 * math.sin(6 * s + ph[3]),
                              center_px=(cam.cx + off[0] * max(0.0, 1.0 - 1.5 * s) + 8.0 * math.sin(11 * s + ph[1]),
                                         cam.cy + off[1] * max(0.0, 1.0 - 1.5 * s) + 6.0 * math.sin(13 * s + ph[2])))
            sc = world.render(pose, deg, cam, seed=int(rng.integers(0, 2**31)))
            out.append(Frame("part2", "synthetic", seed * 1000 + i, sc.image, sc.corners_px, sc.center_px, sc.depth_m,
                             None, group=seed))
    return out


def sitl_set(kind: str, n_worlds: int, per_world: int, base: int) -> list[Frame]:
    """``per_world`` frames of ``kind`` in each of ``n_worlds`` broadened SITL worlds (seeds base ...)."""
    from sitl.world import World

    out: list[Frame] = []
    for k in range(n_worlds):
        seed = base + k
        sc = broad_scenario(seed)
        rng = np.random.default_rng([seed, 0x5E7])
        with World(sc) as w:
            lay = w.layout
            ctr = np.asarray(lay.entrance_center, float)
            normal = np.asarray(lay.entrance_normal, float)  # out of the box, toward the room
            out_yaw = math.atan2(-normal[1], -normal[0])     # facing the box
            ref = None
            if kind == "part2":
                inner = lay.to_world(np.array([lay.t, 0.0, 0.0]))
                # the reference: centred, 0.85 m from the exit, facing it
                w.set_pose(inner - normal * 0.85, out_yaw + math.pi)
                ev, c = _truth(w, "inside")
                ref = (_render(w, rng), c)
            made = tries = 0
            while made < per_world and tries < 40 * per_world:
                tries += 1
                if kind == "part1":
                    d = float(rng.uniform(1.0, 2.6))
                    a = math.radians(float(rng.uniform(-15, 15)))
                    rot = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1.0]])
                    p = ctr + d * (rot @ normal) + np.array([0, 0, rng.uniform(-0.15, 0.15)])
                    p[2] = min(p[2], -0.25)
                    yaw = out_yaw + a + math.radians(float(rng.uniform(-6, 6)))
                    side = "outside"
                elif kind == "empty":
                    r = sc.room
                    p = np.array([rng.uniform(r.x_min_m + 0.5, lay.to_world(np.zeros(3))[0] - 0.5),
                                  rng.uniform(-r.half_width_m + 0.5, r.half_width_m - 0.5),
                                  -rng.uniform(0.5, 2.0)])
                    yaw = out_yaw + math.radians(float(rng.uniform(50, 310)))
                    side = "outside"
                else:
                    inner = lay.to_world(np.array([lay.t, 0.0, 0.0]))
                    d = float(rng.uniform(0.55, 1.0))
                    lat = rng.uniform(-0.12, 0.12)
                    side_dir = np.array([-normal[1], normal[0], 0.0])
                    p = inner - normal * d + side_dir * lat + np.array([0, 0, rng.uniform(-0.08, 0.08)])
                    spread = 25.0 if made % 2 else 8.0   # every other view swung so part of it leaves the frame
                    yaw = out_yaw + math.pi + math.radians(float(rng.uniform(-spread, spread)))
                    side = "inside"
                w.set_pose(p, yaw, roll_rad=float(rng.normal(0, 0.03)), pitch_rad=float(rng.normal(0, 0.03)))
                ev, c = _truth(w, side)
                if kind == "part1" and not (ev.in_image and c[:, 0].min() >= 3 and c[:, 1].min() >= 3
                                            and c[:, 0].max() <= 476 and c[:, 1].max() <= 356):
                    continue
                if kind == "empty" and ev.in_front and np.isfinite(c).all() and (
                        (c[:, 0].max() >= -20) and (c[:, 0].min() <= 500) and (c[:, 1].max() >= -20)
                        and (c[:, 1].min() <= 380)):
                    continue  # any of the box's face near the view: not an empty frame
                if kind == "part2":
                    if not ev.in_front:
                        continue
                    vis = [(0 <= u <= 479 and 0 <= v <= 359) for u, v in c]
                    if made % 2 and all(vis):
                        continue
                    if not made % 2 and not all(vis):
                        continue
                    cx, cy = Q.diagonal_center(c)
                    if not (0 <= cx <= 479 and 0 <= cy <= 359):
                        continue
                img = _render(w, rng)
                if kind == "empty":
                    out.append(Frame(kind, "sitl", seed * 100 + made, img))
                else:
                    out.append(Frame(kind, "sitl", seed * 100 + made, img, c, Q.diagonal_center(c), float(ev.depth_m),
                                     ref, group=seed))
                made += 1
    return out
