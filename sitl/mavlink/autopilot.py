"""The scripted autopilot: PX4 or ArduPilot as MAVSDK sees them, flying the SITL world's vehicle.

:class:`ScriptedAutopilot` answers on one :class:`sitl.mavlink.link.MavLink` as system 1, component 1:
HEARTBEAT (autopilot, type, custom mode, armed), COMMAND_ACK for every COMMAND_LONG (arm/disarm/kill,
takeoff (denied while disarmed), land, DO_SET_MODE, REQUEST_MESSAGE, SET_MESSAGE_INTERVAL, the
capabilities request; anything else UNSUPPORTED), PARAM_SET/PARAM_REQUEST_READ/LIST, and streams
telemetry from the world at the rates asked for.  SET_POSITION_TARGET_LOCAL_NED (LOCAL_NED and BODY_NED
velocities, LOCAL_NED positions, yaw or yaw rate) drives the vehicle under the flavour's offboard rules
(:mod:`sitl.mavlink.flavours`).  The world is stepped by a :class:`sitl.runner.WorldRunner` paced to
the wall clock (its own thread); :meth:`tick` applies the rules and sends what is due.

It records what a test wants to assert: every setpoint's arrival time (:meth:`setpoint_stats`), mode
changes and failsafes (:attr:`events`), the world's truth (collisions, clearance).
"""

from __future__ import annotations

import collections
import logging
import math
import time
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.mavlink.flavours import STREAMABLE, Flavour
from sitl.mavlink.link import MavLink
from sitl.mavlink.messages import CELL_EMPTY_V, CELL_FULL_V, CELLS, MessageBuilder, local_origin
from sitl.runner import ActionStatus, WorldRunner

log = logging.getLogger(__name__)

ACCEPTED, DENIED, UNSUPPORTED, FAILED = (mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_DENIED,
                                         mavlink.MAV_RESULT_UNSUPPORTED, mavlink.MAV_RESULT_FAILED)
_KILL_MAGIC = 21196
#: Position setpoints: P gain (1/s) and speed limit of the position loop (m/s); yaw setpoints: P gain.
KP_POS, VMAX_POS, KP_YAW = 1.2, 0.5, 2.0
#: Height of the lift-off an offboard climb setpoint starts on the ground (m); the setpoint takes over.
OFFBOARD_TAKEOFF_M = 0.3
#: A gap between two ticks longer than this is the emulator stalled (machine load), not the companion.
STALL_S = 0.2
_IGNORE_POS = 0b111
_IGNORE_VEL = 0b111000
_IGNORE_YAW = 1024
_IGNORE_YAW_RATE = 2048
_FORCE = 512


@dataclass(frozen=True)
class State:
    """One snapshot of the vehicle for the telemetry builders (local NED, body FRD, SI)."""

    boot_ms: int
    local_ned: tuple[float, float, float]
    velocity_ned: tuple[float, float, float]
    velocity_body: tuple[float, float, float]
    roll: float
    pitch: float
    yaw: float
    quat_wxyz: tuple[float, float, float, float]
    rates_body: tuple[float, float, float]
    range_down_m: float
    landed_state: int
    battery_pct: float
    voltage_v: float
    current_a: float
    prearm_ok: bool = True


@dataclass(frozen=True)
class Setpoint:
    time_s: float
    frame: int
    position: tuple[float, float, float] | None
    velocity: tuple[float, float, float] | None
    yaw: float | None
    yaw_rate: float | None


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class ScriptedAutopilot:
    """See the module docstring.  ``runner`` is a paced :class:`WorldRunner` (its world needs no camera)."""

    def __init__(self, runner: WorldRunner, flavour: Flavour, link: MavLink, prearm_s: float = 0.0) -> None:
        self.runner = runner
        self.prearm_s = float(prearm_s)  # arming denied until then (pre-arm checks, as while an EKF settles)
        self.world = runner.world
        self.flavour = flavour
        self.link = link
        link.on_message = self.handle
        self.mav = link.mav
        self.origin = local_origin(runner.world)
        self._motion_id: int | None = None   # the take-off or landing under way
        self.builder = MessageBuilder(self.mav, self.origin)
        self.params = dict(flavour.params)
        self.mode = flavour.boot_mode
        self.armed = False
        self.landed_state = mavlink.MAV_LANDED_STATE_ON_GROUND
        self.setpoint: Setpoint | None = None     # the one acting (offboard mode)
        self.last_setpoint_s = -math.inf          # proof of life (any mode)
        self.setpoint_times: collections.deque[float] = collections.deque(maxlen=100_000)
        self.rejected_setpoints = 0
        self.events: list[tuple[float, str]] = []
        self.intervals_s: dict[int, float] = {i: 1.0 / r for i, r in flavour.default_rates_hz.items() if r > 0}
        self._next_due: dict[int, float] = {}
        self._landed_at: float | None = None
        self._next_heartbeat = 0.0
        self._t0 = time.monotonic()
        self.command_counts: collections.Counter[int] = collections.Counter()
        self._after: list = []
        self._last_tick_s = 0.0
        self.stalls: list[tuple[float, float]] = []   # (time, seconds) the autopilot itself was stalled

    # -- clock ------------------------------------------------------------------------------------------
    def now(self) -> float:
        """Seconds since the autopilot started (wall clock; the world is kept at this time)."""
        return time.monotonic() - self._t0

    def _event(self, what: str) -> None:
        self.events.append((round(self.now(), 4), what))
        log.info("%s: %s", self.flavour.name, what)

    def _set_mode(self, mode: str, why: str = "") -> None:
        if mode != self.mode:
            self.mode = mode
            self._event(f"mode {mode}" + (f" ({why})" if why else ""))
            self._next_heartbeat = 0.0  # announce at once

    # -- state ------------------------------------------------------------------------------------------
    @property
    def flying(self) -> bool:
        return self.runner.state().flying

    def pose(self):
        """The vehicle's true pose now (world NED)."""
        return self.runner.state().pose

    def state(self) -> State:
        vs = self.runner.state()
        p = vs.pose
        ox, oy, oz = self.origin
        x, y, z = p.position_ned_m
        vn, ve, vd = p.velocity_ned_m_s
        c, s = math.cos(p.yaw_rad), math.sin(p.yaw_rad)
        frac = vs.battery_pct / 100.0
        return State(
            boot_ms=int(self.now() * 1000), local_ned=(x - ox, y - oy, z - oz), velocity_ned=(vn, ve, vd),
            velocity_body=(c * vn + s * ve, -s * vn + c * ve, vd), roll=p.roll_rad, pitch=p.pitch_rad,
            yaw=p.yaw_rad, quat_wxyz=tuple(p.quat_wxyz), rates_body=tuple(p.rates_body_rad_s),
            range_down_m=vs.height_m if vs.height_m is not None else math.inf, landed_state=self.landed_state,
            battery_pct=vs.battery_pct, voltage_v=CELLS * (CELL_EMPTY_V + (CELL_FULL_V - CELL_EMPTY_V) * frac),
            current_a=4.0 if vs.flying else 0.2, prearm_ok=self.now() >= self.prearm_s)

    # -- receiving --------------------------------------------------------------------------------------
    def handle(self, msg) -> None:
        kind = msg.get_type()
        if kind == "COMMAND_LONG":
            if msg.target_system in (0, self.mav.srcSystem) and msg.target_component in (0, self.mav.srcComponent):
                self._command(msg)
        elif kind == "COMMAND_INT":
            self._ack(msg.command, UNSUPPORTED)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            self._setpoint(msg)
        elif kind == "PARAM_SET":
            self._param_set(msg)
        elif kind == "PARAM_REQUEST_READ":
            self._param_read(msg)
        elif kind == "PARAM_REQUEST_LIST":
            for i, name in enumerate(self.params):
                self._param_value(name, i)

    def _ack(self, command: int, result: int) -> None:
        self.link.send(self.mav.command_ack_encode(command, result, 0, 0, 0, 0))

    def _command(self, m) -> None:
        cmd = int(m.command)
        self.command_counts[cmd] += 1
        handler = _COMMANDS.get(cmd)
        self._after: list = []
        result = handler(self, m) if handler is not None else UNSUPPORTED
        self._ack(cmd, result)
        for reply in self._after:  # requested messages follow their ACK, as PX4 sends them
            self.link.send(reply)

    def _arm(self, m) -> int:
        if m.param1 >= 0.5:
            if not self.armed and self.now() < self.prearm_s:
                self._event("arming denied: pre-arm checks failing")
                return DENIED
            if not self.armed and self.mode in self.flavour.unarmable_modes:
                self._event(f"arming denied: {self.mode} mode not armable")
                return DENIED
            if not self.armed:
                self.armed = True
                self._event("armed")
            return ACCEPTED
        if self.flying and int(m.param2) != _KILL_MAGIC:
            return DENIED  # disarming in the air needs the kill magic
        if self.flying:
            self.runner.estop()
            self._event("killed in the air")
        if self.armed:
            self.armed = False
            self._event("disarmed")
        return ACCEPTED

    def _takeoff(self, m) -> int:
        f = self.flavour
        if not self.armed:
            return DENIED
        if self.flying:
            return ACCEPTED if self.landed_state != mavlink.MAV_LANDED_STATE_LANDING else DENIED
        if f.takeoff_needs_offboard_mode and self.mode != f.offboard_mode:
            return DENIED
        alt = float(m.param7)
        if not (math.isfinite(alt) and alt > 0.0):
            alt = float(self.params.get("MIS_TAKEOFF_ALT", 1.0))
        ceiling = self.world.scenario.room.height_m - 0.3
        alt = min(alt, ceiling)
        self.setpoint = None
        self._motion_id = self.runner.takeoff(alt)
        self.landed_state = mavlink.MAV_LANDED_STATE_TAKEOFF
        self._set_mode(f.takeoff_mode, f"take-off to {alt:.2f} m")
        return ACCEPTED

    def _land(self, m) -> int:
        if not self.flying:
            return ACCEPTED if self.armed else DENIED
        self.setpoint = None
        self._motion_id = self.runner.land()
        self.landed_state = mavlink.MAV_LANDED_STATE_LANDING
        self._set_mode(self.flavour.land_mode)
        return ACCEPTED

    def _do_set_mode(self, m) -> int:
        f = self.flavour
        mode = f.mode_from_command(m.param1, m.param2, m.param3)
        if mode is None:
            return DENIED
        if mode == f.offboard_mode and f.offboard_needs_stream and \
                self.now() - self.last_setpoint_s > f.offboard_loss_s:
            return DENIED  # PX4: stream setpoints first
        if mode == f.land_mode:
            return self._land(m)
        if mode == f.offboard_mode:
            self._set_mode(mode, "offboard requested")
            if self.flying and self.landed_state == mavlink.MAV_LANDED_STATE_IN_AIR:
                self.runner.hold()
            return ACCEPTED
        if mode in (f.hold_mode, "POSCTL", "ALT_HOLD", "LOITER", "POSHOLD", "BRAKE", "AUTO_LOITER"):
            self.setpoint = None
            if self.flying and self.landed_state == mavlink.MAV_LANDED_STATE_IN_AIR:
                self.runner.hold()
            self._set_mode(mode, "requested")
            return ACCEPTED
        if mode in ("STABILIZE", "STABILIZED", "MANUAL", "ALTCTL", "ACRO") and not self.flying:
            self._set_mode(mode, "requested")
            return ACCEPTED
        return DENIED  # missions, RTL, ... are not scripted

    def _request_message(self, m) -> int:
        msg_id = int(m.param1)
        if msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            self._after.append(self.builder.autopilot_version(self.flavour.name))
            return ACCEPTED
        name = STREAMABLE.get(msg_id)
        if name is None:
            return UNSUPPORTED
        self._after.append(self.builder.build(name, self.state()))
        return ACCEPTED

    def _capabilities(self, m) -> int:
        self._after.append(self.builder.autopilot_version(self.flavour.name))
        return ACCEPTED

    def _message_interval(self, m) -> int:
        msg_id, us = int(m.param1), float(m.param2)
        if msg_id not in STREAMABLE:
            log.info("SET_MESSAGE_INTERVAL for message %d denied (not streamed here)", msg_id)
            return DENIED  # ArduPilot answers "No ap_message for mavlink id" this way
        if us < 0:
            self.intervals_s.pop(msg_id, None)
        elif us == 0:
            rate = self.flavour.default_rates_hz.get(msg_id, 0.0)
            if rate > 0:
                self.intervals_s[msg_id] = 1.0 / rate
            else:
                self.intervals_s.pop(msg_id, None)
        else:
            self.intervals_s[msg_id] = max(us * 1e-6, 0.005)  # at most 200 Hz
        self._next_due.pop(msg_id, None)
        return ACCEPTED

    def _setpoint(self, m) -> None:
        now = self.now()
        if m.target_system not in (0, self.mav.srcSystem):
            return
        mask, frame = int(m.type_mask), int(m.coordinate_frame)
        self.setpoint_times.append(now)
        f = self.flavour
        ok_frames = (mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_NED, mavlink.MAV_FRAME_LOCAL_OFFSET_NED,
                     mavlink.MAV_FRAME_BODY_OFFSET_NED)
        pos = None if mask & _IGNORE_POS == _IGNORE_POS else (m.x, m.y, m.z)
        vel = None if mask & _IGNORE_VEL == _IGNORE_VEL else (m.vx, m.vy, m.vz)
        yaw = None if mask & _IGNORE_YAW else m.yaw
        yaw_rate = None if mask & _IGNORE_YAW_RATE else m.yaw_rate
        values = [v for t in (pos, vel) if t is not None for v in t] + [v for v in (yaw, yaw_rate) if v is not None]
        bad = (mask & _FORCE or frame not in ok_frames or (pos is None and vel is None)
               or any(not math.isfinite(v) for v in values) or (vel is not None and max(map(abs, vel)) > 1000)
               or (pos is not None and frame in (mavlink.MAV_FRAME_BODY_NED, mavlink.MAV_FRAME_BODY_OFFSET_NED)))
        if bad:
            self.rejected_setpoints += 1
            if f.name == "ardupilot" and self.mode == f.offboard_mode and self.flying:
                self.setpoint = None
                self.runner.hold()  # ArduCopter stops on a setpoint it cannot use
            return
        if f.name == "ardupilot" and self.mode != f.offboard_mode:
            return  # silently ignored outside GUIDED
        self.last_setpoint_s = now
        sp = Setpoint(now, frame, pos, vel, yaw, yaw_rate)
        if f.offboard_takeoff and self.mode == f.offboard_mode and self.armed and \
                self.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND and vel is not None and vel[2] < -0.1:
            # PX4 takes off in OFFBOARD when the setpoint climbs (MAVSDK's offboard examples do this)
            self._motion_id = self.runner.takeoff(OFFBOARD_TAKEOFF_M)
            self.landed_state = mavlink.MAV_LANDED_STATE_TAKEOFF
            self._event("take-off by an offboard climb setpoint")
        if self.mode == f.offboard_mode and self.landed_state == mavlink.MAV_LANDED_STATE_IN_AIR:
            self.setpoint = sp
        elif f.name == "px4":
            self.setpoint = None  # proof of life only

    def _param_value(self, name: str, index: int) -> None:
        self.link.send(self.mav.param_value_encode(name.encode(), float(self.params[name]),
                                                   mavlink.MAV_PARAM_TYPE_REAL32, len(self.params), index))

    def _param_set(self, m) -> None:
        name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode(errors="replace")
        name = name.rstrip("\0")
        if name in self.params and math.isfinite(m.param_value):
            self.params[name] = float(m.param_value)
        if name in self.params:
            self._param_value(name, list(self.params).index(name))

    def _param_read(self, m) -> None:
        name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode(errors="replace")
        name = name.rstrip("\0")
        names = list(self.params)
        if name not in self.params and 0 <= m.param_index < len(names):
            name = names[m.param_index]
        if name in self.params:
            self._param_value(name, names.index(name))

    # -- per tick ---------------------------------------------------------------------------------------
    def tick(self, now: float) -> None:
        """Apply the setpoint and the flavour's rules, send what is due (the runner steps the world)."""
        w, f = self.runner, self.flavour
        # A real autopilot never stalls; this one can (a loaded machine).  Time it was stalled is not
        # time the companion was silent: shift the proof of life by the stall.
        gap = now - self._last_tick_s
        self._last_tick_s = now
        if gap > STALL_S and math.isfinite(self.last_setpoint_s):
            self.last_setpoint_s += gap
            self.stalls.append((round(now, 3), round(gap, 3)))
        # failsafes
        if self.mode == f.offboard_mode and self.flying and self.landed_state == mavlink.MAV_LANDED_STATE_IN_AIR:
            silent = now - self.last_setpoint_s
            if f.leaves_offboard_on_loss and silent > f.offboard_loss_s:
                self.setpoint = None
                w.hold()
                self._set_mode(f.hold_mode, f"failsafe: no setpoint for {silent:.2f} s")
            elif not f.leaves_offboard_on_loss and self.setpoint is not None and silent > f.offboard_loss_s:
                self.setpoint = None
                w.hold()
                self._event(f"failsafe: no setpoint for {silent:.2f} s, stopped (still {self.mode})")
        if self.setpoint is not None:
            self._drive(self.setpoint)
        self._flight_phase(now)
        self._stream(now)

    def _drive(self, sp: Setpoint) -> None:
        p = self.pose()
        yaw = p.yaw_rad
        c, s = math.cos(yaw), math.sin(yaw)
        vn = ve = vd = 0.0
        body: tuple[float, float, float] | None = None
        if sp.position is not None:
            ox, oy, oz = self.origin
            x, y, z = p.position_ned_m
            ex, ey, ez = sp.position[0] - (x - ox), sp.position[1] - (y - oy), sp.position[2] - (z - oz)
            d = math.sqrt(ex * ex + ey * ey + ez * ez)
            k = min(KP_POS, VMAX_POS / d) if d > 1e-9 else 0.0
            vn, ve, vd = ex * k, ey * k, ez * k
        if sp.velocity is not None:
            if sp.frame in (mavlink.MAV_FRAME_BODY_NED, mavlink.MAV_FRAME_BODY_OFFSET_NED):
                body = sp.velocity  # rotated by yaw only (PX4 >= 1.12, ArduCopter)
            else:
                vn, ve, vd = vn + sp.velocity[0], ve + sp.velocity[1], vd + sp.velocity[2]
        if body is None:
            body = (c * vn + s * ve, -s * vn + c * ve, vd)
        if sp.yaw_rate is not None:
            rate = sp.yaw_rate
        elif sp.yaw is not None:
            rate = KP_YAW * _wrap(sp.yaw - yaw)
        else:
            rate = 0.0
        vmax = self.world.scenario.vehicle.max_speed_m_s
        rmax = self.world.scenario.vehicle.max_yaw_rate_rad_s
        h = math.hypot(body[0], body[1])
        k = 1.0 if h <= vmax else vmax / h
        self.runner.velocity(body[0] * k, body[1] * k, max(-vmax, min(vmax, body[2])),
                             max(-rmax, min(rmax, rate)), timeout_s=self.flavour.offboard_loss_s + 1.0)

    def _flight_phase(self, now: float) -> None:
        f = self.flavour
        # commands reach the world between two control periods: judge by the action, not the first snapshot
        pending = self._motion_id is not None and self.runner.action_status(self._motion_id) is ActionStatus.RUNNING
        flying = self.flying
        if self.landed_state == mavlink.MAV_LANDED_STATE_TAKEOFF and not pending and flying:
            self.landed_state = mavlink.MAV_LANDED_STATE_IN_AIR
            self._event("take-off done")
            if self.mode == f.takeoff_mode and f.takeoff_mode != f.offboard_mode:
                self._set_mode(f.hold_mode, "take-off done")
        if self.landed_state != mavlink.MAV_LANDED_STATE_ON_GROUND and not pending and not flying:
            self.landed_state = mavlink.MAV_LANDED_STATE_ON_GROUND
            self.setpoint = None
            self._landed_at = now
            self._event("on the ground")
        if self._landed_at is not None and self.armed and \
                now - self._landed_at > self.params.get("COM_DISARM_LAND", self.params.get("DISARM_DELAY", 2.0)):
            self.armed = False
            self._landed_at = None
            self._event("disarmed after landing")
            self._next_heartbeat = 0.0

    def _stream(self, now: float) -> None:
        if now >= self._next_heartbeat:
            self._next_heartbeat = now + 1.0
            self.send_heartbeat()
        due = [i for i, iv in self.intervals_s.items() if now >= self._next_due.get(i, 0.0)]
        if not due:
            return
        st = self.state()
        for i in due:
            iv = self.intervals_s[i]
            nxt = self._next_due.get(i, now) + iv
            self._next_due[i] = nxt if nxt > now else now + iv
            self.link.send(self.builder.build(STREAMABLE[i], st))

    def send_heartbeat(self) -> None:
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
        status = mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY
        self.link.send(self.mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, self.flavour.autopilot, base,
                                                 self.flavour.custom_mode(self.mode), status))

    # -- figures ----------------------------------------------------------------------------------------
    def setpoint_stats(self, since_s: float = 0.0, until_s: float = math.inf) -> dict[str, float | int]:
        """Rate and jitter of the setpoints that arrived in ``[since_s, until_s]`` (autopilot clock)."""
        ts = [t for t in self.setpoint_times if since_s <= t <= until_s]
        if len(ts) < 2:
            return {"count": len(ts)}
        gaps = [b - a for a, b in zip(ts, ts[1:])]
        mean = sum(gaps) / len(gaps)
        sd = math.sqrt(sum((g - mean) ** 2 for g in gaps) / len(gaps))
        return {"count": len(ts), "rate_hz": round((len(ts) - 1) / (ts[-1] - ts[0]), 2),
                "interval_mean_ms": round(mean * 1000, 2), "interval_sd_ms": round(sd * 1000, 2),
                "interval_max_ms": round(max(gaps) * 1000, 2)}

    def summary(self) -> dict:
        t, vs = self.world.truth, self.runner.state()
        return {
            "autopilot": self.flavour.name, "mode": self.mode, "armed": self.armed, "flying": vs.flying,
            "collisions": vs.collisions, "min_clearance_m": None if not math.isfinite(vs.min_clearance_m)
            else round(vs.min_clearance_m, 4), "entered": t.entered, "passed_through": t.passed_through,
            "lag_s": round(vs.lag_s, 3),
            "setpoints": self.setpoint_stats(), "rejected_setpoints": self.rejected_setpoints,
            "events": self.events[-50:], "link": vars(self.link.stats), "stalls": self.stalls[-20:],
            "commands": {str(k): v for k, v in sorted(self.command_counts.items())},
        }


_COMMANDS = {
    mavlink.MAV_CMD_COMPONENT_ARM_DISARM: ScriptedAutopilot._arm,
    mavlink.MAV_CMD_NAV_TAKEOFF: ScriptedAutopilot._takeoff,
    mavlink.MAV_CMD_NAV_LAND: ScriptedAutopilot._land,
    mavlink.MAV_CMD_DO_SET_MODE: ScriptedAutopilot._do_set_mode,
    mavlink.MAV_CMD_REQUEST_MESSAGE: ScriptedAutopilot._request_message,
    mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: ScriptedAutopilot._capabilities,
    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: ScriptedAutopilot._message_interval,
}
