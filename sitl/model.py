"""The MJCF model of the world: textured meshes, collision primitives, lights, the vehicle and its camera.

:func:`build_mjcf` writes the MuJoCo XML for a scenario from its :class:`sitl.layout.WorldLayout`: every
surface a visual mesh (group 0) with explicit texture coordinates (textures are declared flat and filled
in after compiling, ``sitl.textures``), separate invisible collision primitives (group 3), the vehicle's
hull (group 4, invisible to its own camera) with the ``fpv`` camera at the pinhole intrinsics of the
scenario (``sitl.render.mujoco_camera_attributes``), directional lights from the lighting seed, and one
distance sensor per box/stand primitive for the clearance (``sitl.truth``).

The inside of the closed box is lit only through the entrance.  Without shadows, the room's lights
would light it through the walls by each face's orientation, so its materials take most of their light
from emission (:data:`INTERIOR_EMISSION`) and little from the lights (:data:`INTERIOR_DIFFUSE`).
"""

from __future__ import annotations

import math

import numpy as np

from companion.geometry import body_from_camera
from sitl.layout import WorldLayout
from sitl.render import mujoco_camera_attributes, pinhole_render_camera
from sitl.scenarios import Scenario
from sitl.truth import CLEARANCE_MARGIN_M

__all__ = ["CAMERA_NAME", "HULL_GEOM", "INTERIOR_DIFFUSE", "INTERIOR_EMISSION", "VEHICLE_BODY", "build_mjcf"]

#: Interior materials: diffuse scale and emission (see build_mjcf): lit mostly "from the entrance".
INTERIOR_DIFFUSE = 0.33
INTERIOR_EMISSION = 1.2
#: The room's own surfaces (their textures' names; and the posters, ``poster_*``), which
#: ``lighting.room_albedo`` darkens; the box, its rim and its stand are not the room's.
ROOM_SURFACES = frozenset({"floor", "ceiling", "wall_front", "wall_back", "wall_side"})
CAMERA_NAME = "fpv"
VEHICLE_BODY = "vehicle"
HULL_GEOM = "vehicle/hull"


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
        elif name in ROOM_SURFACES or name.startswith("poster_"):
            # a dark room around a lit box (lighting.room_albedo < 1): its walls, floor, ceiling and prints
            k, emission = sc.lighting.room_albedo, 0.0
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
    pinhole, _ = pinhole_render_camera(cam.model)  # wider than the camera's image with lens distortion
    camattr = " ".join(f'{k}="{val}"' for k, val in mujoco_camera_attributes(pinhole).items())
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
    <global offwidth="{max(pinhole.width, 64)}" offheight="{max(pinhole.height, 64)}"/>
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
