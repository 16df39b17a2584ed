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

The ``rig`` family (:func:`rig_scenarios`) is the hard family, draw for draw, flown by another rig: other
camera intrinsics (focal length 0.8-1.25 x the paper's, the principal point up to 12 px off the paper's,
radial distortion), the camera tilted -8..+6 deg on its mount and up to 6 cm ahead of the body's centre,
another airframe's dynamics (velocity loop 0.25-0.7 s, vertical 0.2-0.5 s, yaw 0.08-0.25 s, tilt limit
18-30 deg, drag 0.6-1.6 x, mass 0.07-0.10 kg), and another entrance (0.42-0.60 m wide at an aspect of
1.5-1.9, the box grown with a wider one).  The mission is told the rig as a user configures it (the camera
model and mount, the entrance and box sizes); the dynamics it is not told.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from companion.errors import ConfigError
from companion.config import Window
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

__all__ = ["DARK_ROOM_ALBEDO", "HARD_RANGES", "RIG_RANGES", "dark_room_scenarios", "hard_scenarios",
           "rig_scenarios"]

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


#: The ``rig`` family's ranges beyond the hard family's (SI units; angles in radians).
RIG_RANGES = {
    "focal_scale": (0.8, 1.25),
    "abs_principal_offset_px": 12.0,
    "k1": (-0.12, 0.03),
    "k2": (-0.02, 0.05),
    "tilt_rad": (math.radians(-8.0), math.radians(6.0)),
    "offset_forward_m": (0.0, 0.06),
    "velocity_time_constant_s": (0.25, 0.7),
    "vertical_time_constant_s": (0.2, 0.5),
    "yaw_rate_time_constant_s": (0.08, 0.25),
    "max_tilt_rad": (math.radians(18.0), math.radians(30.0)),
    "drag_scale": (0.6, 1.6),
    "mass_kg": (0.07, 0.10),
    "entrance_width_m": (0.42, 0.60),
    "entrance_aspect": (1.5, 1.9),
}


def rig_scenarios(n: int, seed: int = 0) -> list[Scenario]:
    """``n`` scenarios of the ``rig`` family: :func:`hard_scenarios` ``(n, seed)`` each flown by another rig
    (see the module docstring), named ``rig-SEED-i``."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x51B7]))
    r = RIG_RANGES
    u = lambda lo, hi, nd=4: round(float(rng.uniform(lo, hi)), nd)  # noqa: E731
    out = []
    for sc in hard_scenarios(n, seed):
        base = sc.camera.model
        f = u(*r["focal_scale"])
        off = r["abs_principal_offset_px"]
        model = dataclasses.replace(base, fx=round(base.fx * f, 2), fy=round(base.fy * f * u(0.99, 1.01), 2),
                                    cx=round(base.cx + u(-off, off), 2), cy=round(base.cy + u(-off, off), 2),
                                    dist=(u(*r["k1"]), u(*r["k2"]), 0.0, 0.0, 0.0))
        camera = dataclasses.replace(sc.camera, model=model, tilt_rad=u(*r["tilt_rad"]),
                                     offset_m=(u(*r["offset_forward_m"], 3), 0.0, u(-0.01, 0.01, 3)))
        v = sc.vehicle
        mass = u(*r["mass_kg"], 3)
        vehicle = dataclasses.replace(
            v, mass_kg=mass, inertia_kg_m2=tuple(round(i * mass / v.mass_kg, 7) for i in v.inertia_kg_m2),
            velocity_time_constant_s=u(*r["velocity_time_constant_s"], 3),
            vertical_time_constant_s=u(*r["vertical_time_constant_s"], 3),
            yaw_rate_time_constant_s=u(*r["yaw_rate_time_constant_s"], 3),
            max_tilt_rad=u(*r["max_tilt_rad"]), drag_n_per_m_s=round(v.drag_n_per_m_s * u(*r["drag_scale"]), 4),
            vertical_drag_n_per_m_s=round(v.vertical_drag_n_per_m_s * u(*r["drag_scale"]), 4))
        w = u(*r["entrance_width_m"], 3)
        window = Window(w, round(w / u(*r["entrance_aspect"]), 3))
        k = max(1.0, w / sc.window.width_m)  # the box grown with a wider entrance (the paper's thresholds fit it)
        b = sc.box
        box = dataclasses.replace(b, width_m=round(b.width_m * k, 3), height_m=round(b.height_m * k, 3),
                                  depth_m=round(b.depth_m * k, 3),
                                  entrance_height_m=max(b.entrance_height_m, round(b.height_m * k / 2 + 0.01, 3)))
        out.append(dataclasses.replace(sc, name=sc.name.replace("hard-", "rig-", 1), camera=camera,
                                       vehicle=vehicle, window=window, box=box))
    return out
