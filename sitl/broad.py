"""Broadened synthetic image sets for the vision's acceptance figures (issue 9), with exact ground truth.

:mod:`companion.vision.synthetic` makes the project's own test scenes; this module widens them to the
conditions the vision is judged on in worlds it was never tuned in:

* **decoys**: dark rectangles *of the entrance's aspect* (within +-8 %) on the room wall around the box
  face (prints, screens, shelves, picture frames), 0.5-1.6 x the entrance's size, so that from the
  camera's range they look like the entrance at another distance;
* **interiors** lit 0.3-1 x the room and, half of the time, *plainly* textured: soft blotches and a few
  flat-coloured shapes instead of printed cardboard (what SIFT finds least to hold on to); from inside, on
  request, a room beyond *darker* than the box's lit inside, its lit floor across the opening;
* **sensor**: gain 0.6-1.3, offset, shading, sensor noise sigma up to 8, blur up to 1.5 px, JPEG at the
  Tello's bitrate (quality 50-70) on every frame;
* **views**: Part 1 from 1.0-2.6 m, yaw +-15 deg, the whole entrance in view; Part 2 from inside at
  0.55-1.0 m, half of the views with part of the opening out of the frame.

Every generator is a pure function of its seed.  The figures are reported on *held-out* seeds
(:data:`HELDOUT_BASE` and up) that no tuning looked at; tuning uses seeds below :data:`HELDOUT_BASE`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from companion.config import PAPER_CAMERA, CameraModel, Window
from companion.errors import InvalidArgument
from sitl import synthetic as S
from sitl import textures as T

#: Seeds at or above this are held out: never used while tuning the vision.
HELDOUT_BASE = 1_000_000


def broad_degrade(rng: np.random.Generator) -> S.Degrade:
    """The issue's sensor conditions: gain 0.6-1.3, noise <= 8, blur, JPEG 50-70 on every frame."""
    return S.Degrade(gain=float(rng.uniform(0.6, 1.3)), offset=float(rng.uniform(-10, 10)),
                     shading=float(rng.uniform(0, 0.3)),
                     blur_sigma=float(rng.uniform(0.4, 1.5)) if rng.random() < 0.5 else 0.0,
                     noise_sigma=float(rng.uniform(0, 8)), jpeg_quality=int(rng.integers(50, 71)))


def draw_decoys(rng: np.random.Generator, wall: np.ndarray, px_per_m: float, window: Window, count: int,
                keepout: tuple[int, int, int, int] | None, spread_m: tuple[float, float] = (1.6, 1.0)) -> int:
    """Paint ``count`` entrance-aspect decoys on ``wall`` (uint8 BGR, in place), clear of ``keepout``
    (x0, y0, x1, y1 px), within ``spread_m`` of the wall's centre; returns how many were placed."""
    h, w = wall.shape[:2]
    placed = 0
    boxes = [keepout] if keepout is not None else []
    for _ in range(count * 30):
        if placed >= count:
            break
        size = float(rng.uniform(0.5, 1.6))
        aspect = window.aspect * math.exp(rng.uniform(-0.08, 0.08))
        rh = int(window.height_m * size * px_per_m)
        rw = int(rh * aspect)
        x = int(w / 2 + rng.uniform(-spread_m[0], spread_m[0]) * px_per_m - rw / 2)
        y = int(h / 2 + rng.uniform(-spread_m[1], spread_m[1]) * px_per_m - rh / 2)
        if x < 0 or y < 0 or x + rw >= w or y + rh >= h or rw < 8:
            continue
        pad = int(0.05 * px_per_m)
        if any(not (x + rw + pad < b[0] or x - pad > b[2] or y + rh + pad < b[1] or y - pad > b[3]) for b in boxes):
            continue
        wall[y:y + rh, x:x + rw] = T.decoy(rng, rh, rw)
        boxes.append((x, y, x + rw, y + rh))
        placed += 1
    return placed


def draw_face(rng: np.random.Generator, wall: np.ndarray, px_per_m: float, window: Window,
              face_m: tuple[float, float] = (0.75, 0.75)) -> None:
    """Paint the box's front face, centred on the wall (where the opening is), in place: cardboard a
    little lighter or darker than the wall, with a few printed marks clear of the opening."""
    th, tw = wall.shape[:2]
    fw, fh = int(face_m[0] * px_per_m), int(face_m[1] * px_per_m)
    # where :class:`~sitl.synthetic.WallWorld` put its own panel, which this face covers whole (a texel of
    # that panel left at the top and the left outlined those two sides in another shade)
    x0, y0 = int(tw // 2 - face_m[0] * px_per_m / 2), int(th // 2 - face_m[1] * px_per_m / 2)
    base = float(np.median(wall)) * float(rng.choice([rng.uniform(0.55, 0.85), rng.uniform(1.15, 1.45)]))
    face = np.clip(S._surface(rng, fh, fw, min(base, 225.0), "cardboard"), 0, 255).astype(np.uint8)
    ww, wh = window.width_m * px_per_m, window.height_m * px_per_m
    keep = (int(fw / 2 - ww / 2 - 6), int(fh / 2 - wh / 2 - 6), int(fw / 2 + ww / 2 + 6), int(fh / 2 + wh / 2 + 6))
    S._marks(rng, face, int(rng.integers(0, 8)), keep, px_per_m=px_per_m, window_aspect=window.aspect)
    wall[y0:y0 + fh, x0:x0 + fw] = face


def _panel_keepout(world: S.WallWorld) -> tuple[int, int, int, int]:
    th, tw = world.wall.shape[:2]
    side = 0.9 * world.px_per_m  # the box face (<= 0.86 m across) and a margin
    return (int(tw / 2 - side), int(th / 2 - side), int(tw / 2 + side), int(th / 2 + side))


def outside_world(seed: int, window: Window = Window(), *, decoys: int | None = None,
                  kind: str = "outside") -> S.WallWorld:
    """The box face on a room wall with entrance-aspect decoys around it (``kind="none"``: no entrance,
    the decoys anywhere), the interior lit 0.3-1 x the room and plainly textured half of the time."""
    rng = np.random.default_rng([seed, 0xB40AD])
    world = S.WallWorld(int(rng.integers(0, 2**31)), window, kind=kind, distractors=int(rng.integers(0, 3)))
    n = int(rng.integers(1, 4)) if decoys is None else decoys
    keep = _panel_keepout(world) if kind != "none" else None
    wall = np.ascontiguousarray(world.wall)
    if kind != "none":  # the box's front face (the paper's 75 x 75 cm) around the opening
        draw_face(rng, wall, world.px_per_m, window)
    draw_decoys(rng, wall, world.px_per_m, window, n, keep, spread_m=(2.0, 1.2) if keep else (1.0, 0.6))
    world.wall = wall
    if world.has_entrance:
        bh, bw = world.background.shape[:2]
        # the interior lit 0.3-1 x the room, its surfaces taking 0.5-0.8 of that (as the SITL's box)
        lit = float(rng.uniform(0.3, 1.0)) * float(rng.uniform(0.5, 0.8))
        th, tw = wall.shape[:2]
        face_level = float(np.median(wall[th // 2 - 10:th // 2 + 10, tw // 2 - int(0.34 * world.px_per_m):tw // 2 - int(0.28 * world.px_per_m)]))
        if rng.random() < 0.5:
            world.background = T.plain_board(rng, bh, bw, face_level * lit, world.bg_px_per_m)
        else:
            bg = world.background.astype(np.float32)
            bg *= lit * face_level / max(1.0, float(np.median(bg)))
            world.background = np.clip(bg, 0, 255).astype(np.uint8)
    return world


@dataclass(frozen=True)
class Item:
    """One frame of a set: the scene (image and truth) and what it tests (``part1``, ``empty``, ``part2``)."""

    kind: str
    seed: int
    scene: S.Scene


def part1_item(seed: int, camera: CameraModel = PAPER_CAMERA, window: Window = Window()) -> Item:
    """The entrance wholly in view from 1.0-2.6 m, +-15 deg, with decoys around the box."""
    rng = np.random.default_rng([seed, 1])
    world = outside_world(seed, window)
    pose = S.ViewPose(distance_m=float(rng.uniform(1.0, 2.6)), yaw_deg=float(rng.uniform(-15, 15)),
                      pitch_deg=float(rng.uniform(-5, 5)), roll_deg=float(rng.uniform(-5, 5)),
                      center_px=(float(rng.uniform(0.25, 0.75) * camera.width),
                                 float(rng.uniform(0.25, 0.75) * camera.height)))
    pose = S._fit_in_view(world, pose, camera, rng, margin=6.0)
    return Item("part1", seed, world.render(pose, broad_degrade(rng), camera, seed=int(rng.integers(0, 2**31))))


def empty_item(seed: int, camera: CameraModel = PAPER_CAMERA, window: Window = Window()) -> Item:
    """No entrance: a wall with entrance-aspect decoys where the camera looks, from 1.0-4.5 m."""
    rng = np.random.default_rng([seed, 2])
    world = outside_world(seed, window, decoys=int(rng.integers(2, 5)), kind="none")
    pose = S.ViewPose(distance_m=float(rng.uniform(1.0, 4.5)), yaw_deg=float(rng.uniform(-20, 20)),
                      pitch_deg=float(rng.uniform(-5, 5)), roll_deg=float(rng.uniform(-5, 5)))
    return Item("empty", seed, world.render(pose, broad_degrade(rng), camera, seed=int(rng.integers(0, 2**31))))


def inside_world(seed: int, window: Window = Window(), *, plain: bool | None = None,
                 beyond: str = "lighter") -> S.WallWorld:
    """The box's front wall from inside, lit 0.3-1 x the room beyond the opening, plainly textured with
    probability 1/2 (or as ``plain`` says).

    ``beyond="darker"``: the room seen through the opening is *darker* than the box's lit inside (0.35-0.8
    of the wall's level; a dim room, a dark wall beyond), with the room's lit floor across the lower
    10-45 % of the view through it (1.6-2.4 x the room's level): the opening's edges change polarity
    at the horizon, and its inside is no bright quad."""
    if beyond not in ("lighter", "darker"):
        raise InvalidArgument(f"beyond must be 'lighter' or 'darker', got {beyond!r}")
    world = _inside_world(seed, window, plain)
    if beyond == "darker":
        rng = np.random.default_rng([seed, 5])  # its own draws: the "lighter" worlds stay as they were
        wall_level = float(np.median(world.wall))
        bg = world.background.astype(np.float32)
        bg *= wall_level * float(rng.uniform(0.35, 0.8)) / max(1.0, float(np.median(bg)))
        h = bg.shape[0]
        # the background plane (``behind_m`` beyond the wall) is centred on the opening, which shows of it,
        # from 0.75 m, (0.75 + behind) / 0.75 times its own height: the floor across its lower 10-45 %
        seen_half_m = 0.5 * window.height_m * (0.75 + world.behind_m) / 0.75
        horizon = int(h / 2 + (1.0 - 2.0 * float(rng.uniform(0.10, 0.45))) * seen_half_m * world.bg_px_per_m)
        bg[horizon:] *= float(rng.uniform(1.6, 2.4))
        world.background = np.clip(bg, 0, 255).astype(np.uint8)
    return world


def _inside_world(seed: int, window: Window, plain: bool | None) -> S.WallWorld:
    rng = np.random.default_rng([seed, 3])
    world = S.WallWorld(int(rng.integers(0, 2**31)), window, kind="inside")
    plain = bool(rng.random() < 0.5) if plain is None else plain
    room = float(np.median(world.background))
    lit = float(rng.uniform(0.3, 1.0))
    th, tw = world.wall.shape[:2]
    if plain:
        wall = T.plain_board(rng, th, tw, room * lit * float(rng.uniform(0.6, 0.9)), world.px_per_m)
    else:
        wall = world.wall.astype(np.float32)
        wall *= room * lit * 0.8 / max(1.0, float(np.median(wall)))
        wall = np.clip(wall, 0, 255).astype(np.uint8)
    world.wall = wall
    return world


def part2_items(world_seed: int, views: int, camera: CameraModel = PAPER_CAMERA,
                window: Window = Window()) -> tuple[S.Scene, list[Item]]:
    """A reference (centred, 0.85 m, sensor-degraded like the rest) and ``views`` views from 0.55-1.0 m of
    one inside world, every other one partial."""
    world = inside_world(world_seed, window)
    rng = np.random.default_rng([world_seed, 4])
    ref = world.render(S.REFERENCE_POSE, broad_degrade(rng), camera, seed=int(rng.integers(0, 2**31)))
    items = []
    for i in range(views):
        pose = S.random_inside_pose(rng, camera, partial=i % 2 == 1, distance_m=(0.55, 1.0), yaw_deg=12.0)
        sc = world.render(pose, broad_degrade(rng), camera, seed=int(rng.integers(0, 2**31)))
        items.append(Item("part2", world_seed * 1000 + i, sc))
    return ref, items
