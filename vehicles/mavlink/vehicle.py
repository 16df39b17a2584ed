"""A PX4 or ArduPilot vehicle over MAVLink, flown by MAVSDK offboard body-velocity setpoints.

    async with MavlinkVehicle("udpin://0.0.0.0:14540", camera=open_camera("sim:paper-1")) as v:
        await v.takeoff(1.0)                       # arms, takes off, waits until really in the air,
        await v.send_velocity(BodyVelocity(0.3))   # then offboard: setpoints stream from one task

MAVSDK is the native ``mavsdk`` 4.x binding (no mavsdk_server; :mod:`mavsdk.asyncio`).  The backend:

* connects by MAVSDK URL (``udpin://``, ``udpout://``, ``tcpout://``, ``serial://DEV:BAUD``) and waits
  ``connect_timeout_s`` for an autopilot heartbeat, else :class:`VehicleTimeout` saying what to check;
  then up to ``ready_timeout_s`` (120 s) for a position estimate, and retries a refused arm as long
  (a real autopilot's EKF takes 30-90 s to settle after boot);
* asks for the telemetry rates it needs (ArduPilot streams almost nothing by default) and keeps the
  latest of each in :meth:`telemetry`;
* takes off (MAVSDK returns on the ACK; this waits for the in-air state and the height), then starts
  offboard with a zero setpoint and keeps one setpoint task: the latest ``send_velocity`` until
  ``setpoint_timeout_s`` has passed, then hover (the dead-man); a watchdog thread hovers too if the event
  loop itself stalls (MAVSDK would otherwise keep streaming the last setpoint);
* :meth:`move_relative` and :meth:`turn` close the loop on the autopilot's local position and heading;
* an autopilot that leaves offboard on its own (failsafe, pilot) makes the next flight command raise
  :class:`VehicleError` instead of fighting it; closing while flying hovers and hands over to the
  autopilot's hold mode.

The PX4/ArduPilot differences live in :mod:`vehicles.mavlink.profiles`.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
import threading
import time
from typing import AsyncIterator

from companion.config import CameraModel
from vehicles.base import (
    BodyVelocity,
    CommandRejected,
    Frame,
    NotFlying,
    Telemetry,
    Vehicle,
    VehicleConnectionError,
    VehicleError,
    VehicleTimeout,
)
from vehicles.mavlink.profiles import GENERIC, AutopilotProfile, profile_for
from vehicles.mavlink.state import TelemetryState

log = logging.getLogger(__name__)

#: Setpoint task period (s): the dead-man's resolution and the move/turn loop rate.
TICK_S = 0.04
#: The task re-sends an unchanged setpoint this often (MAVSDK also repeats the last one at 20 Hz).
RESEND_S = 0.04
MOVE_TOL_M, MOVE_SETTLE_M, MOVE_SETTLE_S, MOVE_TOL_SPEED = 0.04, 0.07, 1.0, 0.08
MOVE_KP, MOVE_DECEL = 1.5, 0.6
TURN_TOL_RAD, TURN_TOL_RATE, TURN_KP = math.radians(1.5), math.radians(5.0), 2.0


_MAVSDK_LOG = logging.getLogger("mavsdk")
_log_routed = False


def _route_mavsdk_log() -> None:
    """MAVSDK's own log lines into the ``mavsdk`` logger (instead of coloured lines on stderr)."""
    global _log_routed
    if _log_routed:
        return
    from mavsdk import LogLevel, log_subscribe

    levels = {LogLevel.DEBUG: logging.DEBUG, LogLevel.INFO: logging.INFO, LogLevel.WARN: logging.WARNING,
              LogLevel.ERROR: logging.ERROR}

    def handler(level, message, file, line) -> bool:
        _MAVSDK_LOG.log(levels.get(level, logging.INFO), "%s", message)
        return True

    log_subscribe(handler)
    _log_routed = True


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class MavlinkVehicle(Vehicle):
    """See the module docstring.  ``camera`` is a :class:`vehicles.cameras.CameraSource` (or None)."""

    def __init__(self, url: str, *, camera=None, connect_timeout_s: float = 10.0,
                 setpoint_timeout_s: float = 0.5, takeoff_height_m: float = 1.0,
                 max_speed_m_s: float = 1.0, max_yaw_rate_rad_s: float = math.radians(100),
                 ready_timeout_s: float = 120.0) -> None:
        self.url = url
        self.ready_timeout_s = float(ready_timeout_s)  # position estimate at connect, armable at takeoff
        self.camera_source = camera
        self.connect_timeout_s = float(connect_timeout_s)
        self.setpoint_timeout_s = float(setpoint_timeout_s)
        self.takeoff_height_m = float(takeoff_height_m)
        self.max_speed_m_s = float(max_speed_m_s)
        self.max_yaw_rate_rad_s = float(max_yaw_rate_rad_s)
        self.profile: AutopilotProfile = GENERIC
        self.state = TelemetryState()
        self._mavsdk = None
        self._system = None
        self._action = self._offboard = self._telemetry = None
        self._raw_offboard = None
        self._tasks: list[asyncio.Task] = []
        self._command: BodyVelocity = BodyVelocity()
        self._command_s = -math.inf
        self._override = None        # a setpoint of a running move/turn: ("body"|"ned", values)
        self._offboard_on = False
        self._deadman_tripped = False
        self.deadman_trips = 0
        self._wake = asyncio.Event()
        self._loop_alive = time.monotonic()
        self._watchdog: threading.Thread | None = None
        self._watchdog_stop = threading.Event()
        self._closed = False
        self._connected = False

    # -- identity -----------------------------------------------------------------------------------------
    @property
    def name(self) -> str:
        return f"mavlink {self.profile.name} {self.url}"

    @property
    def camera(self) -> CameraModel | None:
        return getattr(self.camera_source, "model", None)

    @property
    def scenario(self):
        """The SITL scenario the ``sim`` camera renders (its box and window), else None."""
        return getattr(self.camera_source, "scenario", None)

    @property
    def truth(self):
        """The ``sim`` camera's truth of the poses this autopilot reported (clearance, penetrations,
        passed through: see :mod:`vehicles.cameras.sim`), else None (a real camera sees no truth)."""
        return getattr(self.camera_source, "truth", None)

    def clock(self) -> float:
        return time.monotonic()

    # -- life cycle ---------------------------------------------------------------------------------------
    async def connect(self) -> None:
        if self._closed:
            raise VehicleConnectionError("this MavlinkVehicle is closed; create a new one")
        if self._connected:
            return
        try:
            from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
            from mavsdk.asyncio.plugins.action import ActionAsync
            from mavsdk.asyncio.plugins.offboard import OffboardAsync
            from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
        except ImportError as exc:
            raise VehicleConnectionError(f"MAVSDK is not installed ({exc}): pip install "
                                         f"'narrow-passage-companion[mavlink]'") from exc
        _route_mavsdk_log()
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        self._mavsdk = Mavsdk(cfg)
        try:
            await self._mavsdk.add_any_connection(self.url)
        except Exception as exc:
            self._destroy()
            raise VehicleConnectionError(
                f"cannot open {self.url!r} ({exc}): check the URL (udpin://0.0.0.0:PORT, udpout://HOST:PORT, "
                f"tcpout://HOST:PORT, serial:///dev/serial0:921600), that the port is free and the serial "
                f"device exists and is readable (dialout group)") from exc
        system = await self._mavsdk.first_autopilot(timeout_s=self.connect_timeout_s)
        if system is None:
            self._destroy()
            raise VehicleTimeout(
                f"no autopilot heartbeat on {self.url} within {self.connect_timeout_s:.0f} s: check that the "
                f"autopilot (or SITL) is running and sends to this port, the wiring/baud rate of a serial link, "
                f"and that the autopilot uses system 1 component 1")
        self._system = system
        self.profile = profile_for((await system.autopilot_type()).name)
        self._action, self._offboard, self._telemetry = ActionAsync(system), OffboardAsync(system), \
            TelemetryAsync(system)
        self._raw_offboard = self._offboard._plugin  # the blocking plugin, for the watchdog thread
        self._connected = True
        await self._request_rates()
        loop_tasks = self.state.subscriptions(self._telemetry, system)
        self._tasks = [asyncio.create_task(c, name=f"mavlink-{n}") for n, c in loop_tasks]
        self._tasks.append(asyncio.create_task(self._setpoint_task(), name="mavlink-setpoints"))
        self._watchdog_stop.clear()
        self._watchdog = threading.Thread(target=self._watchdog_run, name="mavlink-watchdog", daemon=True)
        self._watchdog.start()
        await self._first_telemetry(self.ready_timeout_s)
        if self.camera_source is not None:
            await self.camera_source.open(self)
        log.info("connected to %s autopilot on %s", self.profile.name, self.url)

    async def _first_telemetry(self, timeout_s: float) -> None:
        """Return once position and attitude have arrived (and the battery, if it comes within 2.5 s).
        A real autopilot sends no local position until its EKF has settled (ArduPilot SITL: 30-90 s)."""
        t0 = time.monotonic()
        need = ("position_velocity_ned", "attitude_euler")
        said = False
        while not all(k in self.state.counts for k in need) or \
                (self.state.battery_pct is None and time.monotonic() - t0 < 2.5):
            if time.monotonic() - t0 > timeout_s:
                missing = [k for k in need if k not in self.state.counts]
                if missing:
                    await self.close()
                    raise VehicleTimeout(f"{self.url}: heartbeats but no {', '.join(missing)} within "
                                         f"{timeout_s:.0f} s: check the autopilot streams these (ArduPilot: "
                                         f"SRx_POSITION/SRx_EXTRA1) and that it has a position estimate (or wait longer: "
                                         f"?ready_timeout_s=300)")
                break
            if not said and time.monotonic() - t0 > 3.0:
                log.info("waiting up to %.0f s for the autopilot's position estimate (its EKF settling)", timeout_s)
                said = True
            await asyncio.sleep(0.05)

    async def _arm(self) -> None:
        """Arm, retrying every 2 s while the autopilot refuses (its pre-arm checks still failing: a real
        autopilot's EKF settles 30-90 s after boot), up to ``ready_timeout_s``; then its refusal is raised.
        In the profile's arming mode (:meth:`_to_arm_mode`), asked for before each try."""
        t0 = time.monotonic()
        while True:
            await self._to_arm_mode()
            try:
                await self._action_call("arm", self._action.arm())
                return
            except CommandRejected as exc:
                if time.monotonic() - t0 + 2.0 > self.ready_timeout_s:
                    raise
                if time.monotonic() - t0 < 1.0:
                    log.warning("%s: retrying for up to %.0f s while the autopilot's pre-arm checks settle",
                             exc, self.ready_timeout_s)
                await asyncio.sleep(2.0)

    async def _to_arm_mode(self) -> None:
        """The profile's arming mode (``AutopilotProfile.arm_mode``: ArduPilot's GUIDED) when the autopilot is
        in another, by ``MAV_CMD_DO_SET_MODE``; a refusal is left to the arming to report."""
        want = self.profile.arm_mode
        if want is None or self.state.mode_name == "OFFBOARD":
            return
        from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync, MavlinkMessage

        was, sysid = self.state.mode_name, await self._system.get_system_id()
        fields = {"target_system": sysid, "target_component": 1, "command": 176, "confirmation": 0,
                  "param1": want[0], "param2": want[1], "param3": 0, "param4": 0, "param5": 0, "param6": 0,
                  "param7": 0}
        try:
            ack = await asyncio.wait_for(MavlinkDirectAsync(self._system).send_command(MavlinkMessage(
                message_name="COMMAND_LONG", system_id=0, component_id=0, target_system_id=sysid,
                target_component_id=1, fields_json=json.dumps(fields))), 5.0)
            result = json.loads(ack.fields_json or "{}").get("result")
        except Exception as exc:  # noqa: BLE001 - MavlinkDirectError, a time-out: the arming says the rest
            result = f"no answer ({exc})"
        log.info("%s: mode %s -> the arming mode (DO_SET_MODE %g, %g): %s", self.url, was, *want,
                 "accepted" if result == 0 else f"refused ({result})")
        # until the heartbeat says so, MAVSDK's arm() still sees the old mode, and from LAND it switches to
        # BRAKE (not armable either) before arming
        if result == 0:
            with contextlib.suppress(VehicleTimeout):
                await self._wait("the arming mode", lambda: self.state.mode_name == "OFFBOARD", 2.0)

    async def _request_rates(self) -> None:
        failed = []
        for name, hz in self.profile.rates_hz:
            try:
                await asyncio.wait_for(getattr(self._telemetry, f"set_rate_{name}")(hz), 3.0)
            except Exception as exc:  # TelemetryError, TimeoutError: some autopilots deny some streams
                failed.append(name)
                lvl = logging.WARNING if name in self.profile.required_rates else logging.DEBUG
                log.log(lvl, "set_rate_%s(%s Hz) failed: %s", name, hz, exc)
        self.state.rates_failed = tuple(failed)

    async def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            if self._connected and self.state.in_air and self._offboard_on:
                # never leave the vehicle with its last velocity: hover, then the autopilot's own hold
                with contextlib.suppress(Exception):
                    await asyncio.wait_for(self._send_body(BodyVelocity()), 1.0)
                with contextlib.suppress(Exception):
                    await asyncio.wait_for(self._offboard.stop(), 3.0)
                log.warning("closed while flying: the autopilot holds")
        finally:
            for t in self._tasks:
                t.cancel()
            for t in self._tasks:
                with contextlib.suppress(asyncio.CancelledError, Exception):
                    await t
            self._tasks = []
            self._watchdog_stop.set()
            if self.camera_source is not None:
                with contextlib.suppress(Exception):
                    await self.camera_source.close()
            self._destroy()
            self._connected = False

    def _destroy(self) -> None:
        if self._mavsdk is not None:
            with contextlib.suppress(Exception):
                self._mavsdk.destroy()
            self._mavsdk = None

    def _check(self) -> None:
        if self._closed or not self._connected:
            raise VehicleConnectionError("the MavlinkVehicle is not connected: call connect() or use 'async with'")
        if not self.state.connected:
            raise VehicleConnectionError(f"the link to the autopilot on {self.url} is lost (no heartbeat for 3 s)")

    def _check_flying(self, what: str) -> None:
        self._check()
        if not self.state.in_air:
            raise NotFlying(f"{what}: the vehicle is on the ground; take off first")
        if self._offboard_on and self.state.mode_name not in ("OFFBOARD", "UNKNOWN") and \
                time.monotonic() - self.state.mode_changed_s > 0.5:
            self._offboard_on = False
            raise VehicleError(f"{what}: the autopilot left offboard control (now {self.state.mode_name}); "
                               f"it holds on its own; land or take over")

    # -- setpoints ----------------------------------------------------------------------------------------
    async def _send_body(self, v: BodyVelocity) -> None:
        from mavsdk.plugins.offboard import VelocityBodyYawspeed

        await self._offboard.set_velocity_body(VelocityBodyYawspeed(
            v.forward_m_s, v.right_m_s, v.down_m_s, math.degrees(v.yaw_rate_rad_s)))

    async def _send_ned(self, north: float, east: float, down: float, yaw_rad: float) -> None:
        from mavsdk.plugins.offboard import VelocityNedYaw

        await self._offboard.set_velocity_ned(VelocityNedYaw(north, east, down, math.degrees(yaw_rad)))

    async def _setpoint_task(self) -> None:
        """The one task that sends setpoints: latest command, dead-man to hover, move/turn overrides."""
        last, last_sent_s = None, -math.inf
        while True:
            self._loop_alive = time.monotonic()
            if self._offboard_on:
                if self._override is not None:
                    sp = self._override
                else:
                    fresh = time.monotonic() - self._command_s <= self.setpoint_timeout_s
                    if not fresh and not self._deadman_tripped and self._command != BodyVelocity():
                        self._deadman_tripped = True
                        self.deadman_trips += 1
                        log.warning("no velocity setpoint for %.2f s: hovering", self.setpoint_timeout_s)
                    sp = ("body", self._command if fresh else BodyVelocity())
                if sp != last or time.monotonic() - last_sent_s >= RESEND_S:
                    try:
                        if sp[0] == "body":
                            await self._send_body(sp[1])
                        else:
                            await self._send_ned(*sp[1])
                        last, last_sent_s = sp, time.monotonic()
                    except Exception as exc:
                        log.error("sending the setpoint failed: %s", exc)
            self._wake.clear()
            with contextlib.suppress(asyncio.TimeoutError):
                await asyncio.wait_for(self._wake.wait(), TICK_S)

    def _watchdog_run(self) -> None:
        """Thread: if the event loop stalls, MAVSDK keeps streaming the last setpoint; make it a hover."""
        from mavsdk.plugins.offboard import VelocityBodyYawspeed

        tripped = False
        while not self._watchdog_stop.wait(0.1):
            stalled = time.monotonic() - self._loop_alive > max(self.setpoint_timeout_s, 2 * TICK_S)
            if stalled and not tripped and self._offboard_on:
                tripped = True
                with contextlib.suppress(Exception):
                    self._raw_offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0))
                log.error("event loop stalled: setpoint set to hover from the watchdog")
            elif not stalled:
                tripped = False

    def _set_command(self, cmd: BodyVelocity) -> None:
        self._command = cmd
        self._command_s = time.monotonic()
        self._deadman_tripped = False
        self._wake.set()

    async def _start_offboard(self) -> None:
        from mavsdk.plugins.offboard import OffboardError

        self._set_command(BodyVelocity())
        await self._send_body(BodyVelocity())
        try:
            await self._offboard.start()
        except OffboardError as exc:
            raise CommandRejected(f"the autopilot refused offboard control ({exc}); check its offboard "
                                  f"settings (PX4: COM_RC_IN_MODE, ArduPilot: GUIDED mode allowed)") from exc
        self._offboard_on = True
        self.state.mode_changed_s = time.monotonic()

    # -- flight -------------------------------------------------------------------------------------------
    async def _action_call(self, what: str, coro, timeout_s: float = 10.0) -> None:
        from mavsdk.exceptions import MavsdkError

        try:
            await asyncio.wait_for(coro, timeout_s)
        except asyncio.TimeoutError:
            raise VehicleTimeout(f"{what}: no answer from the autopilot within {timeout_s:.0f} s; check the link") \
                from None
        except MavsdkError as exc:
            text = str(exc)
            if "TIMEOUT" in text.upper():
                raise VehicleTimeout(f"{what}: the autopilot did not acknowledge ({text}); check the link") from exc
            raise CommandRejected(f"{what}: the autopilot refused ({text}); check its pre-arm checks, mode "
                                  f"and battery") from exc

    async def _wait(self, what: str, done, timeout_s: float) -> None:
        t_end = time.monotonic() + timeout_s
        while not done():
            if time.monotonic() > t_end:
                raise VehicleTimeout(f"{what} did not finish within {timeout_s:.1f} s")
            if not self.state.connected:
                raise VehicleConnectionError(f"{what}: the link to the autopilot is lost")
            await asyncio.sleep(TICK_S)

    async def takeoff(self, height_m: float | None = None) -> None:
        self._check()
        if self.state.in_air:
            raise CommandRejected("takeoff: already flying")
        h = self.takeoff_height_m if height_m is None else float(height_m)
        if not (math.isfinite(h) and 0.2 <= h <= 20.0):
            raise CommandRejected(f"takeoff: height {height_m!r} m is outside 0.2 .. 20 m")
        await self._action_call("set_takeoff_altitude", self._action.set_takeoff_altitude(h))
        await self._arm()
        await self._action_call("takeoff", self._action.takeoff())
        # MAVSDK returns on the ACK: wait until really in the air and near the height
        await self._wait("takeoff", lambda: self.state.in_air and self.state.landed_name == "IN_AIR"
                         and -self.state.position_ned_m[2] >= 0.9 * h - 0.05,
                         8.0 + self.profile.takeoff_s_per_m * h)
        await self._start_offboard()

    async def land(self) -> None:
        self._check()
        if not self.state.in_air and not self.state.armed:
            return
        self._override = None
        if self._offboard_on:
            self._offboard_on = False
            with contextlib.suppress(Exception):
                await asyncio.wait_for(self._offboard.stop(), 3.0)
        await self._action_call("land", self._action.land())
        await self._wait("land", lambda: not self.state.in_air, 60.0)
        with contextlib.suppress(VehicleError):
            await self._wait("disarm after landing", lambda: not self.state.armed, 4.0)
        if self.state.armed:
            await self._action_call("disarm", self._action.disarm())

    async def hold(self) -> None:
        self._check()
        if not self.state.in_air:
            return
        self._override = None
        if self._offboard_on and self.state.mode_name in ("OFFBOARD", "UNKNOWN"):
            self._set_command(BodyVelocity())
        else:
            self._offboard_on = False
            await self._action_call("hold", self._action.hold())

    async def send_velocity(self, command: BodyVelocity) -> None:
        self._check_flying("send_velocity")
        if not self._offboard_on:
            await self._start_offboard()
        self._set_command(command.clamped(self.max_speed_m_s, self.max_speed_m_s, self.max_yaw_rate_rad_s))

    async def emergency_stop(self) -> None:
        self._check()
        self._offboard_on = False
        await self._action_call("kill", self._action.kill(), 3.0)

    async def move_relative(self, forward_m: float, right_m: float, down_m: float, speed_m_s: float) -> None:
        self._check_flying("move_relative")
        for n, v in (("forward_m", forward_m), ("right_m", right_m), ("down_m", down_m)):
            if not math.isfinite(v):
                raise CommandRejected(f"move_relative: {n} must be finite, got {v!r}")
        if not (math.isfinite(speed_m_s) and 0.0 < speed_m_s <= self.max_speed_m_s):
            raise CommandRejected(f"move_relative: speed {speed_m_s!r} m/s must be in (0, {self.max_speed_m_s}]")
        if not self._offboard_on:
            await self._start_offboard()
        n0, e0, d0 = self.state.position_ned_m
        yaw = self.state.yaw_rad
        c, s = math.cos(yaw), math.sin(yaw)
        target = (n0 + c * forward_m - s * right_m, e0 + s * forward_m + c * right_m, d0 + down_m)
        dist = math.sqrt(forward_m ** 2 + right_m ** 2 + down_m ** 2)
        t_end = time.monotonic() + 3.0 * dist / speed_m_s + 10.0
        settle = None
        try:
            while True:
                self._check_flying("move_relative")
                p = self.state.position_ned_m
                err = [t - q for t, q in zip(target, p)]
                d = math.sqrt(sum(e * e for e in err))
                spd = math.sqrt(sum(v * v for v in self.state.velocity_ned_m_s))
                settle = (settle or time.monotonic()) if d < MOVE_SETTLE_M else None
                if (d < MOVE_TOL_M and spd < MOVE_TOL_SPEED) or \
                        (settle is not None and time.monotonic() - settle >= MOVE_SETTLE_S):
                    break
                if time.monotonic() > t_end:
                    raise VehicleTimeout(f"move_relative: still {d:.2f} m from the target after "
                                         f"{3.0 * dist / speed_m_s + 10.0:.0f} s")
                v = min(speed_m_s, MOVE_KP * d, math.sqrt(2.0 * MOVE_DECEL * d))
                k = v / d if d > 1e-9 else 0.0
                self._override = ("ned", (err[0] * k, err[1] * k, err[2] * k, yaw))
                self._wake.set()
                await asyncio.sleep(TICK_S)
        finally:
            self._override = None
            self._set_command(BodyVelocity())

    async def turn(self, yaw_rad: float, rate_rad_s: float) -> None:
        self._check_flying("turn")
        if not math.isfinite(yaw_rad):
            raise CommandRejected(f"turn: yaw {yaw_rad!r} must be finite")
        if not (math.isfinite(rate_rad_s) and 0.0 < abs(rate_rad_s) <= self.max_yaw_rate_rad_s + 1e-9):
            raise CommandRejected(f"turn: rate {rate_rad_s!r} rad/s must be in (0, {self.max_yaw_rate_rad_s:.3f}]")
        if not self._offboard_on:
            await self._start_offboard()
        rate = abs(rate_rad_s)
        left, last = float(yaw_rad), self.state.yaw_rad
        p0 = self.state.position_ned_m
        t_end = time.monotonic() + 3.0 * abs(yaw_rad) / rate + 10.0
        try:
            while True:
                self._check_flying("turn")
                yaw = self.state.yaw_rad
                left -= _wrap(yaw - last)
                last = yaw
                if abs(left) < TURN_TOL_RAD and abs(self.state.yaw_rate_rad_s) < TURN_TOL_RATE:
                    break
                if time.monotonic() > t_end:
                    raise VehicleTimeout(f"turn: {math.degrees(left):.1f} deg left after "
                                         f"{3.0 * abs(yaw_rad) / rate + 10.0:.0f} s")
                # hold the position while turning (level frame)
                p = self.state.position_ned_m
                en, ee, ed = p0[0] - p[0], p0[1] - p[1], p0[2] - p[2]
                c, s = math.cos(yaw), math.sin(yaw)
                cmd = BodyVelocity(MOVE_KP * (c * en + s * ee), MOVE_KP * (-s * en + c * ee), MOVE_KP * ed,
                                   max(-rate, min(rate, TURN_KP * left)))
                self._override = ("body", cmd.clamped(0.3, 0.3, rate))
                self._wake.set()
                await asyncio.sleep(TICK_S)
        finally:
            self._override = None
            self._set_command(BodyVelocity())

    # -- sensing ------------------------------------------------------------------------------------------
    def telemetry(self) -> Telemetry:
        return self.state.snapshot()

    def telemetry_history(self, since_s: float) -> tuple[Telemetry, ...]:
        return self.state.history.since(since_s)

    async def frames(self) -> AsyncIterator[Frame]:  # type: ignore[override]
        if self.camera_source is None:
            raise CommandRejected("this MAVLink vehicle has no camera: give --camera SOURCE (a V4L2 device, "
                                  "a stream URL, picamera2 or sim)")
        async for frame in self.camera_source.frames():
            yield frame
