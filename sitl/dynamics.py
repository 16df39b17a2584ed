"""Tello-class quad dynamics and flight software: inner loop, odometry, gusts and the autopilot's modes.

The rigid body lives in MuJoCo (``sitl.world``: a free joint, 80 g, a 17 x 17 x 5 cm box hull for contacts).
This module is the flight controller that MuJoCo's body is driven by, in plain Python floats (it runs at
250 Hz inside a 500 Hz physics loop, so it avoids small numpy arrays):

**Inner loop** (:class:`InnerLoop`, like the Tello's / PX4's multicopter cascade):

* body-velocity setpoint (forward, right, down in the *level* frame, plus yaw rate), clipped to the speed
  limits (1.0 m/s horizontal, 0.8 m/s vertical, 100 deg/s yaw: the Tello's SDK "slow" range);
* velocity loop on the odometry's velocity estimate (so a hovering vehicle drifts with the estimate's
  bias, as a real one does): acceleration = (v_sp - v_est) / tau_v + k_i * integral + drag feed-forward,
  tau_v = ``velocity_time_constant_s`` (0.4 s), vertical tau 0.3 s;
* acceleration -> roll/pitch setpoint (tilt limited to ``max_tilt_rad`` = 25 deg) and collective thrust
  m (g - a_down) / (cos(roll) cos(pitch)), limited to 2 x weight;
* attitude P loop (time constant 0.06 s) -> body-rate setpoints -> rate P loop -> torques (J k (w_sp - w));
  yaw: the yaw-rate setpoint is first-order filtered with ``yaw_rate_time_constant_s`` (0.12 s);
* motor lag: thrust and torques follow their commands with ``motor_time_constant_s`` (20 ms).

Measured step responses (``tests/test_sitl_dynamics.py``, perfect odometry, still air): a 0.3 m/s forward
step reaches 63 % in 0.41 s (designed tau_v = 0.4 s; the drag is part of the designed pole), overshoots by
1.5 % and stays within 2 % after 1.3 s; a 0.3 m/s climb step reaches 63 % in 0.30 s (tau 0.3 s, 2 %
overshoot); a 0.5 rad/s yaw-rate step reaches 63 % in 0.144 s without overshoot.  The integrators (1.0 and
2.5 s^-2 horizontal / vertical) only run within 5 cm/s of the setpoint, so steps do not wind them up while
wind, ground effect and turbulence are still rejected.

**Odometry** (:class:`Odometry`): integrates the true velocity the way a visual-inertial / optical-flow
estimate would get it wrong: body-frame horizontal velocity x (1 + scale error) + a random-walk bias,
rotated by a yaw estimate that drifts (fixed rate + random walk); vertical the same with its own bias.
Positions are in the odometry frame: the vehicle's level frame at switch-on (origin where it stood, x along
its initial heading), like the Tello's.

**Autopilot** (:class:`Autopilot`): the modes the vehicle interface uses: OFF (on the ground, motors off),
TAKEOFF, VELOCITY (setpoint with a dead-man timeout), HOLD (position hold on odometry), MOVE
(``move_relative``: a position loop on odometry with a speed profile), TURN, LAND and ESTOP (motors cut).
Moves end where the *odometry* says the target is, not where the truth is.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from sitl.scenarios import OdometryConfig, VehicleConfig, WindConfig

__all__ = ["Autopilot", "Gusts", "InnerLoop", "Mode", "Odometry", "ou_step", "wrap"]

G = 9.81


def wrap(a: float) -> float:
    """Angle in [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _clip(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else hi if v > hi else v


def ou_step(x: float, dt: float, tau: float, std: float, z: float) -> float:
    """One exact step of an Ornstein-Uhlenbeck process (stationary std ``std``), with N(0,1) draw ``z``."""
    a = math.exp(-dt / tau)
    return a * x + std * math.sqrt(max(0.0, 1.0 - a * a)) * z


class Gusts:
    """Wind: mean + per-axis OU gusts (vertical at 30 % of the horizontal std).  Seeded."""

    def __init__(self, config: WindConfig, rng: np.random.Generator) -> None:
        self.config = config
        self.rng = rng
        self._g = [0.0, 0.0, 0.0]
        if config.gust_std_m_s > 0:  # start from the stationary distribution
            z = rng.standard_normal(3)
            self._g = [config.gust_std_m_s * float(z[0]), config.gust_std_m_s * float(z[1]),
                       0.3 * config.gust_std_m_s * float(z[2])]
        self._buf = None
        self._i = 0

    def step(self, dt: float) -> tuple[float, float, float]:
        c = self.config
        m = c.mean_ned_m_s
        if c.gust_std_m_s <= 0:
            return (m[0], m[1], m[2])
        if self._buf is None or self._i >= len(self._buf):
            self._buf = self.rng.standard_normal((1024, 3)).tolist()
            self._i = 0
        z = self._buf[self._i]
        self._i += 1
        tau, s = c.gust_time_constant_s, c.gust_std_m_s
        g = self._g
        g[0] = ou_step(g[0], dt, tau, s, z[0])
        g[1] = ou_step(g[1], dt, tau, s, z[1])
        g[2] = ou_step(g[2], dt, tau, 0.3 * s, z[2])
        return (m[0] + g[0], m[1] + g[1], m[2] + g[2])


class Odometry:
    """The vehicle's own drifting estimate of position, velocity and yaw (see the module docstring).

    Call :meth:`reset` with the true pose at switch-on, then :meth:`update` every control step with the true
    world velocity and yaw.  ``position`` is in the odometry frame (NED axes rotated by the initial yaw).
    """

    def __init__(self, config: OdometryConfig, rng: np.random.Generator) -> None:
        self.config = config
        self.rng = rng
        on = config.enabled
        self.scale = 1.0 + (float(rng.normal(0.0, config.scale_error_std)) if on else 0.0)
        self.yaw_rate_bias = float(rng.normal(0.0, config.yaw_drift_rate_std_rad_s)) if on else 0.0
        b0 = rng.normal(0.0, config.velocity_bias_std_m_s, 2) if on else np.zeros(2)
        self.bias = [float(b0[0]), float(b0[1])]
        self.vbias = float(rng.normal(0.0, config.vertical_bias_std_m_s)) if on else 0.0
        self.yaw_error = 0.0
        self.position = [0.0, 0.0, 0.0]
        self.velocity_body = [0.0, 0.0, 0.0]  # estimated FRD-level velocity (forward, right, down)
        self.yaw = 0.0
        self._yaw0 = 0.0
        self._yaw_turned = 0.0
        self._yaw_last = 0.0
        self._buf = None
        self._i = 0

    def reset(self, yaw_true: float) -> None:
        self._yaw0 = yaw_true
        self._yaw_turned = 0.0
        self._yaw_last = yaw_true
        self.position = [0.0, 0.0, 0.0]
        self.yaw = 0.0
        self.yaw_error = 0.0

    def _z(self) -> list[float]:
        if self._buf is None or self._i >= len(self._buf):
            self._buf = self.rng.standard_normal((1024, 4)).tolist()
            self._i = 0
        z = self._buf[self._i]
        self._i += 1
        return z

    def update(self, v_world: tuple[float, float, float], yaw_true: float, dt: float,
               moving: bool = True) -> None:
        """Integrate one step.  ``moving`` False (on the ground, motors off) freezes the drift."""
        c = self.config
        vx, vy, vz = v_world
        cy, sy = math.cos(yaw_true), math.sin(yaw_true)
        vf = cy * vx + sy * vy
        vr = -sy * vx + cy * vy
        if c.enabled and moving:
            z = self._z()
            sq = math.sqrt(dt)
            self.bias[0] += c.velocity_bias_walk_m_s_per_sqrt_s * sq * z[0]
            self.bias[1] += c.velocity_bias_walk_m_s_per_sqrt_s * sq * z[1]
            self.vbias += c.vertical_bias_walk_m_s_per_sqrt_s * sq * z[2]
            self.yaw_error += self.yaw_rate_bias * dt + c.yaw_walk_rad_per_sqrt_s * sq * z[3]
            k = self.scale
            mf, mr, md = k * vf + self.bias[0], k * vr + self.bias[1], k * vz + self.vbias
        else:  # perfect, or on the ground with the motors off (no drift accumulates)
            mf, mr, md = vf, vr, vz
        self.velocity_body = [mf, mr, md]
        if c.enabled and c.yaw_scale_error != 0.0:  # a gyro scale error: every turn reads too far or short
            self._yaw_turned += wrap(yaw_true - self._yaw_last)
            self._yaw_last = yaw_true
            self.yaw = wrap((1.0 + c.yaw_scale_error) * self._yaw_turned + self.yaw_error)
        else:
            self.yaw = wrap(yaw_true - self._yaw0 + self.yaw_error)
        ce, se = math.cos(self.yaw), math.sin(self.yaw)
        p = self.position
        p[0] += (ce * mf - se * mr) * dt
        p[1] += (se * mf + ce * mr) * dt
        p[2] += md * dt


class InnerLoop:
    """Velocity/yaw-rate setpoint -> attitude -> collective thrust and body torques (see module docstring)."""

    def __init__(self, config: VehicleConfig, dt: float) -> None:
        self.c = config
        self.dt = dt
        self.m = config.mass_kg
        self.J = config.inertia_kg_m2
        # the drag is part of the plant's damping: the loop gain makes the closed-loop pole 1 / tau
        self.kv = max(0.5 / config.velocity_time_constant_s,
                      1.0 / config.velocity_time_constant_s - config.drag_n_per_m_s / self.m)
        self.kvz = max(0.5 / config.vertical_time_constant_s,
                       1.0 / config.vertical_time_constant_s - config.vertical_drag_n_per_m_s / self.m)
        self.katt = 1.0 / config.attitude_time_constant_s
        self.krate = 4.0 * self.katt
        self.kyaw_rate = 1.0 / (0.25 * config.yaw_rate_time_constant_s)
        self.reset()

    def reset(self) -> None:
        self.i_f = self.i_r = self.i_d = 0.0
        self.r_sp_f = 0.0
        self.thrust = 0.0
        self.tau = [0.0, 0.0, 0.0]
        self.roll_sp = self.pitch_sp = 0.0

    def update(self, sp: tuple[float, float, float, float], v_est: tuple[float, float, float],
               roll: float, pitch: float, rates: tuple[float, float, float],
               thrust_ratio_hint: float = 1.0, landing: bool = False) -> tuple[float, tuple[float, float, float]]:
        """One control step.  ``sp`` = (forward, right, down, yaw rate), ``v_est`` the estimated level-frame
        velocity, ``rates`` the body angular velocity (p, q, r).  Returns (thrust N, body torque N m).
        ``landing``: the vertical integral also runs while the vehicle stays put short of its descent
        setpoint (a landing's: held up by the ground effect and an integral left from the flight, a vehicle
        hovered 4-7 cm above the floor until the landing timed out)."""
        c, dt = self.c, self.dt
        vf_sp, vr_sp, vd_sp, r_sp = sp
        h = math.hypot(vf_sp, vr_sp)
        if h > c.max_speed_m_s:
            vf_sp, vr_sp = vf_sp * c.max_speed_m_s / h, vr_sp * c.max_speed_m_s / h
        vd_sp = _clip(vd_sp, -c.max_vertical_speed_m_s, c.max_vertical_speed_m_s)
        r_sp = _clip(r_sp, -c.max_yaw_rate_rad_s, c.max_yaw_rate_rad_s)
        ef, er, ed = vf_sp - v_est[0], vr_sp - v_est[1], vd_sp - v_est[2]
        ki = c.velocity_integral_gain
        a_max = G * math.tan(c.max_tilt_rad)
        drag = c.drag_n_per_m_s / self.m
        af = self.kv * ef + ki * self.i_f + drag * vf_sp
        ar = self.kv * er + ki * self.i_r + drag * vr_sp
        ad = self.kvz * ed + c.vertical_integral_gain * self.i_d + c.vertical_drag_n_per_m_s / self.m * vd_sp
        ah = math.hypot(af, ar)
        if ah > a_max:
            af, ar = af * a_max / ah, ar * a_max / ah
        elif abs(ef) < 0.05 and abs(er) < 0.05:
            # integrate only near the setpoint and when not saturated (conditional integration: the
            # integral rejects wind and model errors without winding up during steps)
            self.i_f = _clip(self.i_f + ef * dt, -1.0, 1.0)
            self.i_r = _clip(self.i_r + er * dt, -1.0, 1.0)
        if abs(ed) < 0.05 or (landing and abs(v_est[2]) < 0.05):
            self.i_d = _clip(self.i_d + ed * dt, -1.0, 1.0)
        pitch_sp = math.atan2(-af, G)
        roll_sp = math.atan2(ar * math.cos(pitch_sp), G)
        self.roll_sp, self.pitch_sp = roll_sp, pitch_sp
        ad = _clip(ad, -0.8 * G, 0.8 * G)
        cc = max(0.5, math.cos(roll) * math.cos(pitch))
        t_cmd = self.m * (G - ad) / cc / max(0.5, thrust_ratio_hint)
        t_cmd = _clip(t_cmd, 0.0, c.max_thrust_to_weight * self.m * G)
        # attitude -> rates
        self.r_sp_f += (r_sp - self.r_sp_f) * min(1.0, dt / c.yaw_rate_time_constant_s)
        p_sp = self.katt * wrap(roll_sp - roll)
        q_sp = self.katt * wrap(pitch_sp - pitch)
        # euler yaw rate -> body z rate (small-angle kinematics)
        r_body_sp = self.r_sp_f * math.cos(roll) * math.cos(pitch)
        p, q, r = rates
        J = self.J
        tx = J[0] * self.krate * (p_sp - p)
        ty = J[1] * self.krate * (q_sp - q)
        tz = J[2] * self.kyaw_rate * (r_body_sp - r)
        # motor lag
        a = min(1.0, dt / c.motor_time_constant_s)
        self.thrust += (t_cmd - self.thrust) * a
        tau = self.tau
        tau[0] += (tx - tau[0]) * a
        tau[1] += (ty - tau[1]) * a
        tau[2] += (tz - tau[2]) * a
        return self.thrust, (tau[0], tau[1], tau[2])


class Mode(enum.Enum):
    OFF = "off"            # on the ground, motors off
    TAKEOFF = "takeoff"
    VELOCITY = "velocity"  # following send_velocity setpoints (dead-man -> HOLD)
    HOLD = "hold"          # position hold on odometry
    MOVE = "move"
    TURN = "turn"
    LAND = "land"
    ESTOP = "estop"        # motors cut, falling/resting


#: Modes in which the vehicle is flying (contacts with the floor count as collisions in these).
AIRBORNE = frozenset({Mode.VELOCITY, Mode.HOLD, Mode.MOVE, Mode.TURN})


@dataclass
class MoveTarget:
    x: float
    y: float
    z: float
    yaw: float
    speed: float


class Autopilot:
    """The flight modes on top of :class:`InnerLoop` and :class:`Odometry` (no MuJoCo here).

    :meth:`setpoint` gives the velocity setpoint for the current mode from the odometry, called by the world
    every control step with the sim time, the downward range (body-centre height above the surface below)
    and the true vertical speed (for touchdown detection).
    """

    #: Position loop gains and limits used by MOVE / HOLD / TAKEOFF / TURN, for a vehicle whose velocity
    #: responds within ``REF_VELOCITY_TAU_S`` (the default airframe's) and its yaw rate within
    #: ``REF_YAW_TAU_S``.  A slower vehicle gets them scaled down by the ratio, as its own autopilot's tuning
    #: would have them (a 1.5 /s position loop on a 0.9 s velocity response overshot a 1.1 m move by 16 cm
    #: in still air): :attr:`kp_move`, :attr:`decel`, :attr:`kp_yaw`.
    KP_MOVE = 1.5       # 1/s
    DECEL = 0.6         # m/s^2 used for the braking profile
    KP_HOLD = 1.2       # 1/s
    HOLD_SPEED = 0.3    # m/s
    KP_YAW = 2.5        # 1/s
    REF_VELOCITY_TAU_S = 0.4
    REF_YAW_TAU_S = 0.3
    MOVE_TOL_M = 0.03
    MOVE_TOL_SPEED = 0.1
    #: Under disturbances (turbulence inside the box) a move also ends once it has stayed within this
    #: distance of its target for ``SETTLE_TIME_S`` (the Tello's "go" answers "ok" the same way).
    SETTLE_TOL_M = 0.07
    SETTLE_TIME_S = 1.0
    TURN_TOL_RAD = math.radians(1.0)
    TURN_TOL_RATE = math.radians(4.0)
    TAKEOFF_SPEED = 0.6
    LAND_SPEED = 0.4

    def __init__(self, vehicle: VehicleConfig, odometry: Odometry) -> None:
        self.vehicle = vehicle
        self.odo = odometry
        slow = max(vehicle.velocity_time_constant_s, vehicle.vertical_time_constant_s) / self.REF_VELOCITY_TAU_S
        self.kp_move = self.KP_MOVE / max(1.0, slow)
        self.decel = self.DECEL / max(1.0, slow)
        self.kp_yaw = self.KP_YAW / max(1.0, vehicle.yaw_rate_time_constant_s / self.REF_YAW_TAU_S)
        self.mode = Mode.OFF
        self.motors_on = False
        self.command: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
        self.command_time = 0.0
        self.timeout_s = 0.5
        self.deadman_trips = 0
        self.target: MoveTarget | None = None
        self.done = True
        self._touch_t: float | None = None
        self._turn_left = 0.0
        self._turn_last = 0.0
        self._settle_t: float | None = None
        self._half_h = vehicle.airframe.height_m / 2

    # -- commands ------------------------------------------------------------------------------------
    def _hold_here(self) -> None:
        p = self.odo.position
        self.target = MoveTarget(p[0], p[1], p[2], self.odo.yaw, self.HOLD_SPEED)
        self.mode = Mode.HOLD

    def takeoff(self, climb_m: float) -> None:
        p = self.odo.position
        self.target = MoveTarget(p[0], p[1], p[2] - climb_m, self.odo.yaw, self.TAKEOFF_SPEED)
        self.mode = Mode.TAKEOFF
        self.motors_on = True
        self.done = False

    def velocity(self, sp: tuple[float, float, float, float], t: float, timeout_s: float) -> None:
        self.command = sp
        self.command_time = t
        self.timeout_s = timeout_s
        self.mode = Mode.VELOCITY
        self.done = True

    def hold(self) -> None:
        self._hold_here()
        self.done = True

    def move(self, forward: float, right: float, down: float, speed: float) -> None:
        p, yaw = self.odo.position, self.odo.yaw
        c, s = math.cos(yaw), math.sin(yaw)
        self.target = MoveTarget(p[0] + c * forward - s * right, p[1] + s * forward + c * right, p[2] + down,
                                 yaw, speed)
        self.mode = Mode.MOVE
        self._settle_t = None
        self.done = False

    def turn(self, yaw: float, rate: float) -> None:
        """Turn by ``yaw`` (any size: 2 pi is a full turn; positive clockwise from above)."""
        p = self.odo.position
        self.target = MoveTarget(p[0], p[1], p[2], wrap(self.odo.yaw + yaw), abs(rate))
        self._turn_left = float(yaw)
        self._turn_last = self.odo.yaw
        self.mode = Mode.TURN
        self.done = False

    def land(self) -> None:
        p = self.odo.position
        self.target = MoveTarget(p[0], p[1], p[2], self.odo.yaw, self.LAND_SPEED)
        self.mode = Mode.LAND
        self._touch_t = None
        self.done = False

    def estop(self) -> None:
        self.mode = Mode.ESTOP
        self.motors_on = False
        self.done = True

    # -- per control step ------------------------------------------------------------------------------
    def _goto(self, tgt: MoveTarget, speed: float) -> tuple[float, float, float]:
        """Velocity (level frame) toward ``tgt`` with a braking profile."""
        p = self.odo.position
        ex, ey, ez = tgt.x - p[0], tgt.y - p[1], tgt.z - p[2]
        d = math.sqrt(ex * ex + ey * ey + ez * ez)
        if d < 1e-6:
            return (0.0, 0.0, 0.0)
        v = min(speed, self.kp_move * d, math.sqrt(2.0 * self.decel * d))
        vx, vy, vz = ex / d * v, ey / d * v, ez / d * v
        c, s = math.cos(self.odo.yaw), math.sin(self.odo.yaw)
        return (c * vx + s * vy, -s * vx + c * vy, vz)

    def _yaw_rate_to(self, yaw: float, limit: float) -> float:
        return _clip(self.kp_yaw * wrap(yaw - self.odo.yaw), -limit, limit)

    def setpoint(self, t: float, range_down_m: float, vz_true: float,
                 yaw_rate_true: float) -> tuple[float, float, float, float]:
        m = self.mode
        v = self.vehicle
        if m is Mode.VELOCITY:
            if t - self.command_time > self.timeout_s:
                self.deadman_trips += 1
                self._hold_here()
                m = Mode.HOLD
            else:
                return self.command
        tgt = self.target
        if m is Mode.HOLD:
            vf, vr, vd = self._goto(tgt, self.HOLD_SPEED)
            return (vf, vr, vd, self._yaw_rate_to(tgt.yaw, v.max_yaw_rate_rad_s))
        if m is Mode.TAKEOFF:
            vf, vr, vd = self._goto(tgt, self.TAKEOFF_SPEED)
            if abs(tgt.z - self.odo.position[2]) < 0.03 and abs(vz_true) < 0.1:
                self.done = True
                self.mode = Mode.HOLD
            return (vf, vr, vd, self._yaw_rate_to(tgt.yaw, v.max_yaw_rate_rad_s))
        if m is Mode.MOVE:
            vf, vr, vd = self._goto(tgt, tgt.speed)
            p = self.odo.position
            err = math.sqrt((tgt.x - p[0]) ** 2 + (tgt.y - p[1]) ** 2 + (tgt.z - p[2]) ** 2)
            vb = self.odo.velocity_body
            spd = math.sqrt(vb[0] ** 2 + vb[1] ** 2 + vb[2] ** 2)
            if err < self.SETTLE_TOL_M:
                if self._settle_t is None:
                    self._settle_t = t
            else:
                self._settle_t = None
            if (err < self.MOVE_TOL_M and spd < self.MOVE_TOL_SPEED) or \
                    (self._settle_t is not None and t - self._settle_t >= self.SETTLE_TIME_S):
                self.done = True
                self.mode = Mode.HOLD
            return (vf, vr, vd, self._yaw_rate_to(tgt.yaw, v.max_yaw_rate_rad_s))
        if m is Mode.TURN:
            vf, vr, vd = self._goto(tgt, self.HOLD_SPEED)
            self._turn_left -= wrap(self.odo.yaw - self._turn_last)  # what is left of the turn
            self._turn_last = self.odo.yaw
            err = self._turn_left
            rate = _clip(self.kp_yaw * err, -tgt.speed, tgt.speed)
            if abs(err) < self.TURN_TOL_RAD and abs(yaw_rate_true) < self.TURN_TOL_RATE:
                self.done = True
                self.mode = Mode.HOLD
            return (vf, vr, vd, rate)
        if m is Mode.LAND:
            vf, vr, _ = self._goto(MoveTarget(tgt.x, tgt.y, self.odo.position[2], tgt.yaw, 0.2), 0.2)
            above = range_down_m - self._half_h
            vd = self.LAND_SPEED if above > 0.25 else max(0.15, self.LAND_SPEED * above / 0.25)
            if above < 0.012 and abs(vz_true) < 0.05:
                if self._touch_t is None:
                    self._touch_t = t
                elif t - self._touch_t > 0.2:
                    self.mode = Mode.OFF
                    self.motors_on = False
                    self.done = True
            else:
                self._touch_t = None
            return (vf, vr, vd, 0.0)
        return (0.0, 0.0, 0.0, 0.0)

    @property
    def airborne(self) -> bool:
        return self.mode in AIRBORNE
