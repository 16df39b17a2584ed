"""The ``hard`` scenario family: worlds the mission is not tuned on, at the edges of what it must fly.

Each draw (reproducible from ``seed``) varies, beyond :func:`sitl.scenarios.randomise.random_scenarios`:

* camera 5-30 fps and 50-250 ms of latency (plus up to 30 ms of jitter and up to 3 % dropped frames);
* gusts a velocity loop does not fully reject (0.1-0.35 m/s std, 0.5-2 s correlation) and a mean wind up
  to 0.15 m/s; stronger pushes near the walls (wall suction 2-5 % of thrust, recirculation 1-2 % of the
  weight inside the box);
* odometry: a scale error drawn with a std of up to 1 % (within 2 % in 95 % of the flights), a gyro
  yaw-scale error of up to +-2 % (uniform), a larger velocity bias and a faster bias walk;
* the box yawed up to +-20 deg to the start line and its entrance centre 0.6-1.6 m above the floor;
* dim (interior 0.25-0.65) and plain (few prints) interiors, 0-12 distractors on the walls;
* starts 1.8-3.5 m from the entrance plane (along the box's axis) and up to 2 m to the side, heading
  along the start line +-20 deg: the entrance may start at the edge of the view or outside it.

Draws follow one fixed order: new ranges must come after the existing ones, never between them.

The ``dark`` family (:func:`dark_room_scenarios`) is the hard family, draw for draw, in a dark room: the
room's own surfaces take ``lighting.room_albedo`` = 0.2-0.7 x the box's ``box_interior`` (from a stream of
their own, so ``dark-S-i`` is ``hard-S-i`` with only the room darkened).  From inside, the exit then shows
a room darker than the box's inside, its lit floor a horizon across the opening: the view in which the
reference capture and the edges from the motion prior must work without a bright opening.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from companion.errors import ConfigError
from sitl.scenarios.schema import (
    AeroConfig,
    BoxPlacement,
    CameraConfig,
    LightingConfig,
    OdometryConfig,
    Scenario,
    StartPose,
    TextureConfig,
    WindConfig,
)

__all__ = ["DARK_ROOM_ALBEDO", "HARD_RANGES", "dark_room_scenarios", "hard_scenarios"]

#: The ranges of the family (SI units; angles in radians).
HARD_RANGES = {
    "fps": (5.0, 30.0),
    "latency_s": (0.05, 0.25),
    "gust_std_m_s": (0.10, 0.35),
    "box_abs_yaw_rad": math.radians(20.0),
    "entrance_height_m": (0.6, 1.6),
    "distance_m": (1.8, 3.5),
    "abs_side_m": 2.0,
    "abs_start_yaw_rad": math.radians(20.0),
    "start_height_m": (0.4, 1.8),
    "odometry_scale_std": 0.01,
    "yaw_scale": 0.02,
}


def hard_scenarios(n: int, seed: int = 0) -> list[Scenario]:
    """``n`` scenarios of the hard family, reproducible from ``seed`` (see the module docstring)."""
    if not isinstance(n, int) or n < 0:
        raise ConfigError(f"the number of hard scenarios must be a whole number >= 0, got {n!r}")
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x4A2D]))
    r = HARD_RANGES
    out: list[Scenario] = []
    u = lambda lo, hi, nd=3: round(float(rng.uniform(lo, hi)), nd)  # noqa: E731
    for i in range(n):
        sub = int(rng.integers(0, 2**62))
        box_yaw = u(-r["box_abs_yaw_rad"], r["box_abs_yaw_rad"], 4)
        h_e = u(*r["entrance_height_m"])
        box = BoxPlacement(front_x_m=3.5, center_y_m=0.0, entrance_height_m=max(h_e, 0.38), yaw_rad=box_yaw)
        dist = u(*r["distance_m"])
        side = u(-r["abs_side_m"], r["abs_side_m"])
        # the start, in the box's frame: dist in front of the entrance plane, side across it
        c, s = math.cos(box_yaw), math.sin(box_yaw)
        x = box.front_x_m - c * dist - s * side
        y = box.center_y_m - s * dist + c * side
        x = min(max(x, -2.2), 3.0)
        y = min(max(y, -3.6), 3.6)
        line_yaw = math.atan2(box.center_y_m - y, box.front_x_m - x)  # the start line, toward the entrance
        yaw = round(line_yaw + float(rng.uniform(-r["abs_start_yaw_rad"], r["abs_start_yaw_rad"])), 4)
        h = u(*r["start_height_m"])
        fps = u(*r["fps"], 1)
        camera = CameraConfig(
            fps=fps,
            latency_s=u(*r["latency_s"]),
            latency_jitter_s=u(0.0, 0.03),
            drop_prob=u(0.0, 0.03),
            noise_std_dn=u(1.0, 6.0, 2),
            gain_jitter_std=u(0.0, 0.04),
            auto_exposure=bool(rng.random() < 0.8),
            motion_blur=bool(rng.random() < 0.5),
            exposure_time_s=min(0.012, round(0.9 / fps, 4)),
        )
        lighting = LightingConfig(
            seed=int(rng.integers(0, 2**31)),
            brightness=u(0.5, 1.4),
            ambient=u(0.15, 0.4),
            box_interior=u(0.25, 0.65),
            lights=int(rng.integers(1, 6)),
        )
        textures = TextureConfig(seed=int(rng.integers(0, 2**31)), distractors=int(rng.integers(0, 13)),
                                 print_density=u(0.0, 1.5) if rng.random() < 0.6 else u(0.0, 0.3))
        ang = float(rng.uniform(0.0, 2.0 * math.pi))
        mean = u(0.0, 0.15)
        wind = WindConfig(mean_ned_m_s=(round(mean * math.cos(ang), 3), round(mean * math.sin(ang), 3), 0.0),
                          gust_std_m_s=u(*r["gust_std_m_s"]), gust_time_constant_s=u(0.5, 2.0, 2))
        aero = AeroConfig(wall_force_ratio=u(0.02, 0.05), turbulence_force_ratio=u(0.01, 0.02))
        odometry = OdometryConfig(
            scale_error_std=u(0.0, r["odometry_scale_std"], 4),
            velocity_bias_std_m_s=0.005,
            velocity_bias_walk_m_s_per_sqrt_s=0.002,
            yaw_scale_error=u(-r["yaw_scale"], r["yaw_scale"], 4),
        )
        out.append(Scenario(name=f"hard-{seed}-{i}", seed=sub % 2**31,
                      start=StartPose(position_ned_m=(round(x, 3), round(y, 3), -h), yaw_rad=yaw),
                      box=box, camera=camera, lighting=lighting, textures=textures, wind=wind, aero=aero,
                      odometry=odometry))
    return out


#: The ``dark`` family's room albedo, as a fraction of each scenario's ``lighting.box_interior``.
DARK_ROOM_ALBEDO = (0.2, 0.7)


def dark_room_scenarios(n: int, seed: int = 0) -> list[Scenario]:
    """``n`` scenarios of the ``dark`` family: :func:`hard_scenarios` ``(n, seed)`` each in a dark room
    (see the module docstring), named ``dark-SEED-i``."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0xDA4C]))
    out = []
    for sc in hard_scenarios(n, seed):
        albedo = round(sc.lighting.box_interior * float(rng.uniform(*DARK_ROOM_ALBEDO)), 3)
        out.append(dataclasses.replace(sc, name=sc.name.replace("hard-", "dark-", 1),
                                       lighting=dataclasses.replace(sc.lighting, room_albedo=albedo)))
    return out
