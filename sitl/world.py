"""The SITL world: the paper's box on a stand in a room, a Tello-class quad and its camera, stepped in MuJoCo.

**World frame**: NED, metres: origin on the floor at the paper's reference start point; x north =
forward, toward the box; y east = right; z down; the floor is the plane z = 0 (heights are -z).  MuJoCo
runs directly in this frame (gravity ``(0, 0, +9.81)``), so no axis conversion exists anywhere.  The body
frame is FRD and its MuJoCo quaternion is body -> world; yaw is NED yaw (clockwise-positive from above).
The box, its stand, the room and the box frame are :mod:`sitl.layout`'s; the MJCF is :mod:`sitl.model`'s.

:class:`World` owns one MuJoCo model for one :class:`sitl.scenarios.Scenario` and steps it one control
period at a time (:meth:`World.step`: sensors, the flight software of ``sitl.dynamics``, drag, wind and
gusts, proximity aerodynamics of ``sitl.aero`` and turbulence inside the box, then
``physics.control_decimation`` physics steps at ``1 / physics.timestep_s``).  Around the steps it keeps
the ground truth (:attr:`World.truth`, :mod:`sitl.truth`) and runs the camera (:attr:`World.camera`,
:mod:`sitl.camera`).  Ground truth for scoring: :meth:`World.pose`, :meth:`World.camera_pose`,
:meth:`World.project_entrance` (true corners in the current camera, with lens distortion if the model has
it).  Every random draw comes from the scenario's seed, in independent streams (rendering never changes
the physics).  Drivers step it through :class:`sitl.runner.WorldRunner`.
"""

from __future__ import annotations

import math
from typing import Callable

import mujoco
import numpy as np

from companion.geometry import body_from_camera
from companion.errors import InvalidArgument, StateError
from sitl import aero
from sitl.camera import Camera, RenderedFrame
from sitl.dynamics import Autopilot, Gusts, InnerLoop, Mode, Odometry, ou_step
from sitl.layout import WorldLayout, euler_from_rows, quat_rows
from sitl.model import CAMERA_NAME, HULL_GEOM, VEHICLE_BODY, build_mjcf
from sitl.scenarios import Scenario
from sitl.textures import world_textures
from sitl.truth import CLEARANCE_MARGIN_M, Collision, EntranceView, TruePose, Truth, TruthTracker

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
                                       (sc.window.width_m, sc.window.height_m), sc.textures.interior,
                                       sc.textures.decoys)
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
        # random streams (independent, so rendering never changes the physics)
        ss = np.random.SeedSequence([int(sc.seed), 0x51D])
        s_gust, s_odo, s_turb, s_sensor, s_frames, s_height = ss.spawn(6)
        self.gusts = Gusts(sc.wind, np.random.default_rng(s_gust))
        self.odometry = Odometry(sc.odometry, np.random.default_rng(s_odo))
        self._turb_rng = np.random.default_rng(s_turb)
        self._turb = [0.0, 0.0, 0.0]
        self._turb_buf: list = []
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
        self.range_down_m = math.inf
        self.wind_ned_m_s = (0.0, 0.0, 0.0)
        af = sc.vehicle.airframe
        self._tracker = TruthTracker(m, self.data, self.layout, self.hull_id,
                                     (af.size_m / 2, af.size_m / 2, af.height_m / 2), sc.box.stand)
        self.truth: Truth = self._tracker.truth
        self.trace: list[tuple[float, float, float, float, float]] = []
        self._trace_every = max(0, int(trace_every))
        self._n_control = 0
        self.flight_time_s = 0.0
        self.camera = Camera(m, self.data, CAMERA_NAME, sc.camera, np.random.default_rng(s_frames),
                             np.random.default_rng(s_sensor), render=render, frame_buffer=frame_buffer)
        self.closed = False
        # initial state
        mujoco.mj_forward(m, self.data)
        self.odometry.reset(self.pose().yaw_rad)
        self._sense_range()
        self.height_measured_m = self.range_down_m

    def _fill_textures(self) -> None:
        m = self.model
        for name, img in self.textures.items():
            tid = m.texture(f"tex_{name}").id
            adr, h, w, c = m.tex_adr[tid], m.tex_height[tid], m.tex_width[tid], m.tex_nchannel[tid]
            if (h, w) != img.shape[:2] or c != 3:
                raise InvalidArgument(f"texture {name}: model has {w}x{h}x{c}, image {img.shape}")
            m.tex_data[adr:adr + h * w * 3] = np.ascontiguousarray(img).reshape(-1)

    # -- state ------------------------------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        return float(self.data.time)

    def pose(self) -> TruePose:
        """The vehicle's true pose (world NED, body FRD)."""
        d = self.data
        x, y, z, qw, qx, qy, qz = d.qpos[:7].tolist()
        vx, vy, vz, p, q, r = d.qvel[:6].tolist()
        roll, pitch, yaw = euler_from_rows(quat_rows(qw, qx, qy, qz))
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
        self._sense_range()
        self.height_measured_m = self.range_down_m

    def score_pose(self, time_s: float, airborne: bool = True) -> None:
        """After :meth:`set_pose`: update :attr:`truth` as if the vehicle had flown to this pose at
        ``time_s`` (inside/entered/exited, clearance, a penetration of the box or room is a collision).
        Kinematic truth for a vehicle flown by an external autopilot, sampled as often as it is called."""
        d = self.data
        d.time = float(time_s)
        x, y, z, qw, qx, qy, qz = d.qpos[:7].tolist()
        tr = self._tracker
        tr.update_inside(x, y, z, quat_rows(qw, qx, qy, qz), float(time_s))
        tr.begin_period(tuple(d.qvel[:3].tolist()), airborne)
        tr.after_physics_step()  # mj_forward in set_pose computed the contacts and distance sensors
        tr.end_period(x, y, z)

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

    def _sense_range(self) -> None:
        """Cast the six rays from the rotor plane (for the proximity effects and the range sensor)."""
        x, y, z, qw, qx, qy, qz = self.data.qpos[:7].tolist()
        self._cast_rays(x, y, z, quat_rows(qw, qx, qy, qz))

    def _cast_rays(self, x: float, y: float, z: float, R) -> None:
        ph = self.scenario.vehicle.prop_height_m
        self._ray_pnt[0] = x - R[0][2] * ph
        self._ray_pnt[1] = y - R[1][2] * ph
        self._ray_pnt[2] = z - R[2][2] * ph
        mujoco.mj_multiRay(self.model, self.data, self._ray_pnt, self._ray_dirs, self._ray_group, True,
                           self.body_id, self._ray_geom, self._ray_dist, None, 6, 20.0)
        self._rays = [dd if dd >= 0 else math.inf for dd in self._ray_dist.tolist()]
        self.range_down_m = self._rays[0] - ph

    def _aero(self, R) -> tuple[float, float, float, float]:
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
            raise StateError("the world is closed: build a new World")
        m, d = self.model, self.data
        sc = self.scenario
        v = sc.vehicle
        dtc = self.control_dt
        x, y, z, qw, qx, qy, qz = d.qpos[:7].tolist()
        vx, vy, vz, wp, wq, wr = d.qvel[:6].tolist()
        R = quat_rows(qw, qx, qy, qz)  # body -> world
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R
        roll, pitch, yaw = euler_from_rows(R)
        ap = self.autopilot
        on = ap.motors_on
        t = float(d.time)
        # sensors
        self.odometry.update((vx, vy, vz), yaw, dtc, moving=on)
        self._cast_rays(x, y, z, R)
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
            ratio, wfx, wfy, _ = self._aero(R)
            thrust, tau = self.inner.update(sp, self.odometry.velocity_body, roll, pitch, (wp, wq, wr),
                                            landing=ap.mode is Mode.LAND)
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
        inside = self._tracker.update_inside(x, y, z, R, t)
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
        truth, camera = self._tracker, self.camera
        truth.begin_period((vx, vy, vz), ap.airborne)
        for _ in range(self.decimation):
            mujoco.mj_step(m, d)
            truth.after_physics_step()
            if d.time >= camera.next_exposure_s - 1e-9:
                camera.expose()
        truth.end_period(x, y, z)
        self._n_control += 1
        if self._trace_every and self._n_control % self._trace_every == 0:
            self.trace.append((float(d.time), x, y, z, yaw))

    # -- camera (see sitl.camera) -----------------------------------------------------------------------
    @property
    def render_enabled(self) -> bool:
        return self.camera.render_enabled

    @property
    def streaming(self) -> bool:
        """Whether exposures are rendered and delivered (exposures happen, and are counted, either way)."""
        return self.camera.streaming

    @streaming.setter
    def streaming(self, on: bool) -> None:
        self.camera.streaming = bool(on)

    @property
    def pending(self):
        """Frames exposed and not yet delivered (oldest first)."""
        return self.camera.pending

    @property
    def frames_rendered(self) -> int:
        return self.camera.frames_rendered

    @property
    def frames_dropped(self) -> int:
        return self.camera.frames_dropped

    @property
    def render_time_s(self) -> float:
        return self.camera.render_time_s

    def render_clean(self) -> np.ndarray:
        """Render the camera now, RGB, without the sensor model (for tests and ground truth)."""
        return self.camera.render_clean()

    def render_pinhole(self) -> np.ndarray:
        """Render the camera now, RGB: what the sensor model takes (padded for a distorting lens)."""
        return self.camera.render_pinhole()

    def render_frame(self, t: float | None = None) -> np.ndarray:
        """Render the camera now with the sensor model: the BGR image the camera would deliver."""
        return self.camera.render_frame(t)

    def pop_delivered(self, now: float | None = None) -> list[RenderedFrame]:
        """Frames whose delivery time has come (oldest first), removed from :attr:`pending`."""
        return self.camera.pop_delivered(now)

    def next_delivery_s(self) -> float:
        return self.camera.next_delivery_s()

    # -- life cycle -------------------------------------------------------------------------------------
    def release_renderer(self) -> None:
        """Free the renderer's GL context (from the thread that rendered last); the next render makes a
        new one in the thread that asks for it."""
        self.camera.release_renderer()

    def close(self) -> None:
        """Free the renderer (GL context); the world cannot step afterwards.  Safe to call twice."""
        self.camera.release_renderer()
        self.closed = True

    def __enter__(self) -> "World":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
