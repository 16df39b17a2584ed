"""Random scenarios: the start region, the entrance-in-view test and the seeded generator.

:func:`random_scenarios` draws the start from :data:`RANDOM_START_REGION` (rejecting starts from which the
entrance is not fully in view of the camera at the hover pose), plus yaw, lighting, textures, noise,
latency, gusts and wall-effect switches.  The same ``seed`` gives the same scenarios (and so the same
flights): new ranges must draw after the existing ones, never between them.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from companion.errors import ConfigError
from companion.validators import check_seed
from companion.geometry import body_from_camera, rot_z
from sitl.scenarios.schema import (
    AeroConfig,
    CameraConfig,
    LightingConfig,
    Scenario,
    StartPose,
    TextureConfig,
    WindConfig,
)

__all__ = ["RANDOM_START_REGION", "entrance_in_view", "random_scenarios"]

#: Region random starts are drawn from (world NED, the default box pose): x, y, hover height (m), |yaw|.
#: Starts from which any entrance corner would project closer than ``margin_px`` to the image border (or
#: behind the camera) at the hover pose are rejected and drawn again.
RANDOM_START_REGION = {
    "x_m": (-0.5, 1.5),
    "y_m": (-1.5, 1.5),
    "height_m": (0.3, 2.0),
    "abs_yaw_rad": math.radians(20.0),
    "margin_px": 8.0,
}


def entrance_in_view(scenario: Scenario, margin_px: float = 0.0) -> bool:
    """Whether all four entrance corners project inside the image (by ``margin_px``) from the hover pose.

    Uses the camera mount (offset, tilt) with the vehicle level at the start position and yaw.
    """
    b = scenario.box
    cy, sy = math.cos(b.yaw_rad), math.sin(b.yaw_rad)
    p0 = np.array([b.front_x_m, b.center_y_m, -b.entrance_height_m])
    corners = []
    for u, v in scenario.window.corners_m():
        corners.append(p0 + np.array([-sy * u, cy * u, v]))
    x, y, z = scenario.start.position_ned_m
    z = -scenario.start.height_m
    r_wb = rot_z(scenario.start.yaw_rad)
    r_wc = r_wb @ body_from_camera(scenario.camera.tilt_rad)
    cam_pos = np.array([x, y, z]) + r_wb @ np.asarray(scenario.camera.offset_m)
    pc = (np.asarray(corners) - cam_pos) @ r_wc  # rows: R_wc^T (p - c)
    if np.any(pc[:, 2] <= 0.05):
        return False
    uv = scenario.camera.model.project(pc)
    m = scenario.camera.model
    return bool(np.all((uv[:, 0] >= margin_px) & (uv[:, 0] <= m.width - 1 - margin_px)
                       & (uv[:, 1] >= margin_px) & (uv[:, 1] <= m.height - 1 - margin_px)))


def random_scenarios(n: int, seed: int = 0) -> list[Scenario]:
    """``n`` randomized scenarios, reproducible from ``seed``.

    Varied: start position (within :data:`RANDOM_START_REGION`, entrance in view), yaw, lighting (seed,
    brightness 0.6-1.3, ambient, the interior lit 0.3-1 x), textures (seed, distractors, print density,
    half of the interiors plain, 0-4 entrance-aspect decoys on the walls), sensor noise (sigma 0.5-8),
    latency (60-200 ms), exposure jitter and auto-exposure, JPEG at quality 50-70 (80 %), defocus blur
    (30 %), gusts (0-0.15 m/s) and the wall-effect switches (each on with probability 0.8).  The paper's
    box and camera are kept.
    """
    if not isinstance(n, int) or n < 0:
        raise ConfigError(f"the number of random scenarios must be a whole number >= 0, got {n!r}")
    check_seed("the random seed", seed)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5C3A]))
    reg = RANDOM_START_REGION
    out: list[Scenario] = []
    for i in range(n):
        sub = int(rng.integers(0, 2**62))
        for _attempt in range(200):
            x = float(rng.uniform(*reg["x_m"]))
            y = float(rng.uniform(*reg["y_m"]))
            h = float(rng.uniform(*reg["height_m"]))
            yaw = float(rng.uniform(-reg["abs_yaw_rad"], reg["abs_yaw_rad"]))
            cand = Scenario(name=f"random-{seed}-{i}", seed=sub % 2**31,
                            start=StartPose(position_ned_m=(round(x, 3), round(y, 3), -round(h, 3)),
                                            yaw_rad=round(yaw, 4)))
            if entrance_in_view(cand, reg["margin_px"]):
                break
        else:  # pragma: no cover - the region is chosen so that this does not happen
            raise ConfigError("could not draw a random start with the entrance in view")
        camera = CameraConfig(
            latency_s=round(float(rng.uniform(0.06, 0.2)), 3),
            noise_std_dn=round(float(rng.uniform(0.5, 8.0)), 2),
            gain_jitter_std=round(float(rng.uniform(0.0, 0.03)), 3),
            auto_exposure=bool(rng.random() < 0.8),
            motion_blur=bool(rng.random() < 0.3),
        )
        lighting = LightingConfig(
            seed=int(rng.integers(0, 2**31)),
            brightness=round(float(rng.uniform(0.6, 1.3)), 3),
            ambient=round(float(rng.uniform(0.2, 0.4)), 3),
            box_interior=round(float(rng.uniform(0.3, 1.0)), 3),
            lights=int(rng.integers(2, 6)),
        )
        textures = TextureConfig(seed=int(rng.integers(0, 2**31)), distractors=int(rng.integers(0, 8)),
                                 print_density=round(float(rng.uniform(0.6, 1.5)), 3))
        wind = WindConfig(gust_std_m_s=round(float(rng.uniform(0.0, 0.15)), 3))
        aero = AeroConfig(ground_effect=bool(rng.random() < 0.8), ceiling_effect=bool(rng.random() < 0.8),
                          wall_effect=bool(rng.random() < 0.8), box_turbulence=bool(rng.random() < 0.8))
        # the vision's conditions (issue 9), from a stream of their own (every earlier draw stays as it was):
        # plain interiors, entrance-aspect decoys on the walls, the video link's JPEG (Tello: about quality
        # 50-70), defocus blur
        vr = np.random.default_rng(np.random.SeedSequence([int(seed), 0x1559, i]))
        textures = dataclasses.replace(textures, interior="plain" if vr.random() < 0.5 else "printed",
                                       decoys=int(vr.integers(0, 5)))
        camera = dataclasses.replace(camera, jpeg_quality=int(vr.integers(50, 71)) if vr.random() < 0.8 else 0,
                                     blur_sigma_px=round(float(vr.uniform(0.4, 1.2)), 2) if vr.random() < 0.3
                                     else 0.0)
        out.append(dataclasses.replace(cand, camera=camera, lighting=lighting, textures=textures,
                                       wind=wind, aero=aero))
    return out


