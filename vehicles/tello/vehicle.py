"""A DJI/Ryze Tello (SDK 1.3/2.0/3.0 over UDP) as a :class:`vehicles.base.Vehicle`.

    async with TelloVehicle(TelloSettings()) as v:           # 192.168.10.1, ports 8889/8890/11111
        await v.takeoff(); await v.send_velocity(BodyVelocity(0.2, 0, 0, 0)); ...

or ``open_vehicle("tello://HOST[:PORT]?state_port=..&video_port=..&local_host=..")``.

* Commands: one in flight (:class:`~vehicles.tello.link.CommandLink`).  Settings and reads are repeated
  when their reply is lost; motions (takeoff, land, moves, turns) are never resent blindly: while waiting
  the state tells whether the drone started (then a lost reply is a finished motion once it is still
  again) or not (then the command itself was lost and sending it again is safe).
* ``rc``: one task streams the setpoint at ``rc_rate_hz`` while flying (this is also the keepalive inside
  the drone's 15 s auto-land); with no new setpoint for ``setpoint_timeout_s`` it sends ``rc 0 0 0 0``.
* State: parsed at 10 Hz into :class:`Telemetry` (odometry integrated from ``vgx``/``vgy``, height from
  ``h``); malformed datagrams are counted and skipped; stale state is logged and shown by
  :attr:`state_age_s`.
* Video: PyAV in a thread, newest frame only, resized to the camera model (:mod:`vehicles.tello.video`).
* Safety: leaving ``async with`` on an exception, cancellation or Ctrl-C sends ``rc 0 0 0 0`` and then
  ``land``; :meth:`emergency_stop` sends ``emergency`` (the motors stop, the drone falls).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from dataclasses import dataclass
from typing import Any, AsyncIterator

from companion.config import PAPER_CAMERA, CameraModel
from companion.errors import ConfigError
from vehicles.base import (HOVER, BodyVelocity, CommandRejected, Frame, NotFlying, Telemetry, TelemetryLog,
                           Vehicle, VehicleConnectionError, VehicleTimeout)
from vehicles.tello import protocol as P
from vehicles.tello.link import CommandLink, StateReceiver
from vehicles.tello.state import TelloState
from vehicles.tello.video import VideoReceiver

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TelloSettings:
    """Where the drone is and how the backend paces itself (defaults: a Tello on its own Wi-Fi)."""

    host: str = "192.168.10.1"
    command_port: int = 8889
    state_port: int = 8890
    video_port: int = 11111
    local_host: str = "0.0.0.0"
    local_command_port: int = 0
    rc_rate_hz: float = 20.0
    setpoint_timeout_s: float = 0.5
    state_stale_s: float = 1.0
    frame_timeout_s: float = 3.0
    first_frame_timeout_s: float = 10.0
    video: bool = True
    #: Exposure to the arrival of a frame's last datagram.  The Tello's stream carries no timestamps, so
    #: frames are stamped ``arrival - video_latency_s``; the controller schedules its gains on the latency
    #: it sees (150 ms: Wi-Fi + encoder + one frame of parser wait; measure yours and set it).
    video_latency_s: float = 0.15

    def __post_init__(self) -> None:
        for name in ("command_port", "state_port", "video_port"):
            v = getattr(self, name)
            if not (isinstance(v, int) and 1 <= v <= 65535):
                raise ConfigError(f"tello {name} must be a port 1..65535, got {v!r}")
        if not (isinstance(self.local_command_port, int) and 0 <= self.local_command_port <= 65535):
            raise ConfigError(f"tello local_command_port must be 0..65535, got {self.local_command_port!r}")
        if not 2.0 <= self.rc_rate_hz <= 50.0:
            raise ConfigError(f"tello rc_rate_hz must be in 2..50 Hz, got {self.rc_rate_hz!r}")
        for name in ("setpoint_timeout_s", "state_stale_s", "frame_timeout_s", "first_frame_timeout_s"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"tello {name} must be > 0")
        if not (isinstance(self.video_latency_s, (int, float)) and 0.0 <= self.video_latency_s <= 2.0):
            raise ConfigError(f"tello video_latency_s must be in 0..2 s (exposure to arrival), got {self.video_latency_s!r}")


_OK = lambda r: P.classify_reply(r) != "value"      # noqa: E731  (control commands: ok or an error)
_READ = lambda r: P.classify_reply(r) != "ok"       # noqa: E731  (reads: a value or an error, never "ok")


class TelloVehicle(Vehicle):
    """See the module docstring.  ``camera``: the model frames are resized to (default the paper's)."""

    def __init__(self, settings: TelloSettings | None = None, camera: CameraModel | None = None):
        self.settings = s = settings or TelloSettings()
        self._camera = camera or PAPER_CAMERA
        self.setpoint_timeout_s = s.setpoint_timeout_s
        self._link = CommandLink(s.host, s.command_port, s.local_host, s.local_command_port)
        self._state = StateReceiver(s.host, s.local_host, s.state_port)
        self._state.listeners.append(self._integrate)
        self._history = TelemetryLog()
        self._video = VideoReceiver(s.host, s.local_host, s.video_port, (self._camera.width, self._camera.height))
        self._flying = False
        self._setpoint: tuple[BodyVelocity, float] = (HOVER, 0.0)
        self._rc_task: asyncio.Task | None = None
        self._connected = False
        self._closed = False
        self._position = [0.0, 0.0, 0.0]
        self._last_integrated: float | None = None
        self._stale_logged = False
        self._ground_since: float | None = None
        self.counters = {"resent_lost_commands": 0, "lost_motion_replies": 0, "deadman_stops": 0, "rc_sent": 0}

    # -- identity ---------------------------------------------------------------------------------------
    @property
    def name(self) -> str:
        return f"tello {self.settings.host}:{self.settings.command_port}"

    @property
    def camera(self) -> CameraModel:
        return self._camera

    def clock(self) -> float:
        return time.monotonic()

    @property
    def state_age_s(self) -> float:
        return self._state.age_s()

    def stats(self) -> dict[str, Any]:
        """Counters of the links (for logs and the flight summary)."""
        ls, vs = self._link.stats, self._video.stats
        return {**self.counters, "commands_sent": ls.sent, "stale_replies": ls.stale_replies,
                "reply_timeouts": ls.timeouts, "state_good": self._state.good,
                "state_malformed": self._state.malformed, "video_frames": vs.frames,
                "video_decode_errors": vs.decode_errors, "video_dropped_frames": vs.dropped_frames}

    # -- life cycle -------------------------------------------------------------------------------------
    async def connect(self) -> None:
        if self._closed:
            raise VehicleConnectionError("this TelloVehicle is closed; create a new one")
        if self._connected:
            return
        try:
            await self._link.open()
            await self._state.open()
            if self.settings.video:
                self._video.start()
            try:
                await self._setup("command")
            except VehicleTimeout as exc:
                raise VehicleConnectionError(
                    f"no answer from a Tello at {self.settings.host}:{self.settings.command_port}: join the "
                    f"drone's Wi-Fi (TELLO-xxxxxx), switch it on, and try again") from exc
            await self._state.wait_first(5.0)
            if self.settings.video:
                await self._setup("streamon")
        except BaseException:
            await self.close()
            raise
        self._connected = True
        self._rc_task = asyncio.create_task(self._rc_loop(), name="tello-rc")
        log.info("connected to %s (SDK %s state)", self.name, self._state.latest.sdk if self._state.latest else "?")

    async def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._connected = False
        if self._rc_task is not None:
            self._rc_task.cancel()
            with contextlib.suppress(BaseException):
                await self._rc_task
        if self._flying and self._link.is_open:  # a last try: stop and land (no wait)
            with contextlib.suppress(Exception):
                self._link.send("rc 0 0 0 0")
                self._link.send("land")
        self._video.stop()
        self._state.close()
        self._link.close()

    async def __aexit__(self, exc_type, exc, tb) -> None:
        if self._flying and self._link.is_open:
            with contextlib.suppress(Exception):
                self._link.send("rc 0 0 0 0")
        await super().__aexit__(exc_type, exc, tb)

    def _check(self) -> None:
        if not self._connected:
            raise VehicleConnectionError("the TelloVehicle is not connected: call connect() or use 'async with'")

    def _check_flying(self, what: str) -> None:
        self._check()
        if not self._flying:
            raise NotFlying(f"{what}: the Tello is on the ground; take off first")

    # -- commands ---------------------------------------------------------------------------------------
    async def _setup(self, text: str, kind: str = "setup") -> str:
        """A harmless command (setting or read): repeated when its reply is lost."""
        k = P.KINDS[kind]
        accept = _READ if kind == "read" else _OK
        last: Exception | None = None
        for _ in range(k.tries):
            try:
                reply = await self._link.request(text, k.timeout_s, accept=accept)
            except VehicleTimeout as exc:
                last = exc
                continue
            if P.classify_reply(reply) == "error":
                raise CommandRejected(f"the Tello refused {text!r}: {reply}")
            return reply
        assert last is not None
        raise VehicleTimeout(f"the Tello did not answer {text!r} in {k.tries} tries; check the Wi-Fi link") from last

    async def read(self, query: str) -> str:
        """A read command (``battery?``, ``sdk?``, ``tof?`` ...): the raw reply text (an error reply, e.g.
        ``unknown command: sdk?`` from SDK 1.3 firmware, raises :class:`CommandRejected`)."""
        self._check()
        return await self._setup(query, "read")

    async def _motion(self, text: str, timeout_s: float, expected_s: float, what: str, kind: str) -> None:
        """A motion: sent once, resent (up to ``KINDS[kind].tries`` sends) only when the state shows the
        drone never started it."""
        if what != "takeoff":
            await self._settle(2.0)
        tries = P.KINDS[kind].tries
        for attempt in range(1, tries + 1):
            snap = self._state.latest
            started = False
            verdict = ""
            start_window = 3.0 if what == "takeoff" else 2.0

            def on_wait(elapsed: float) -> bool:
                nonlocal started, verdict
                if self._state.age_s() > 0.5 or snap is None:
                    return False  # no fresh state: cannot tell, keep waiting for the reply
                if not started and self._moved(snap):
                    started = True
                if not started and elapsed > start_window and attempt < tries:
                    verdict = "lost"
                    return True
                if started and elapsed > expected_s * 0.5 + 1.0 and self._still_for(1.0):
                    verdict = "done"
                    return True
                return False

            reply = await self._link.request(text, timeout_s, accept=_OK, min_delay_s=min(0.3 * expected_s, 1.0),
                                             on_wait=on_wait)
            if reply == "" and verdict == "lost":
                self.counters["resent_lost_commands"] += 1
                log.warning("%r: the drone did not start (state unchanged for %.1f s): the command was lost, "
                            "sending it again", text, start_window)
                continue
            if reply == "":
                self.counters["lost_motion_replies"] += 1
                log.warning("%r: no reply, but the state shows the motion done; not resending", text)
                return
            if P.classify_reply(reply) == "error":
                raise CommandRejected(f"the Tello refused {text!r}: {reply}")
            return
        raise VehicleTimeout(f"{what}: the Tello never started {text!r} in {tries} sends; check the link")

    async def _settle(self, max_s: float) -> None:
        """Hover until the state shows the drone still (so that motion after a send is the command's)."""
        t_end = time.monotonic() + max_s
        while time.monotonic() < t_end and not self._still_for(0.4):
            self._send_rc(HOVER)
            await asyncio.sleep(0.1)

    def _moved(self, snap: TelloState) -> bool:
        s = self._state.latest
        if s is None:
            return False
        dyaw = abs((s.yaw_deg - snap.yaw_deg + 180) % 360 - 180)
        return (dyaw >= 3 or abs(s.h_cm - snap.h_cm) >= 5 or abs(s.tof_cm - snap.tof_cm) >= 8
                or max(abs(s.vgx_dm_s), abs(s.vgy_dm_s), abs(s.vgz_dm_s)) >= 1)

    def _still_for(self, window_s: float) -> bool:
        now = time.monotonic()
        recent = [st for t, st in self._state.history if now - t <= window_s]
        if len(recent) < 2:
            return False
        return all(max(abs(st.vgx_dm_s), abs(st.vgy_dm_s), abs(st.vgz_dm_s)) == 0 for st in recent) and \
            max(st.h_cm for st in recent) - min(st.h_cm for st in recent) <= 2 and \
            max(st.yaw_deg for st in recent) - min(st.yaw_deg for st in recent) <= 1

    # -- flight -----------------------------------------------------------------------------------------
    async def takeoff(self, height_m: float | None = None) -> None:
        self._check()
        if self._flying:
            raise CommandRejected("takeoff: already flying")
        if height_m is not None and not (math.isfinite(height_m) and 0.2 <= height_m <= 10.0):
            raise CommandRejected(f"takeoff: height {height_m!r} m is outside 0.2 .. 10 m")
        self._setpoint = (HOVER, self.clock())
        await self._motion("takeoff", P.KINDS["takeoff"].timeout_s, 4.0, "takeoff", "takeoff")
        self._flying = True
        self._ground_since = None
        if height_m is not None and self._state.latest is not None:
            dz = height_m - self._state.latest.h_cm / 100.0
            if abs(dz) >= P.MOVE_MIN_CM / 100.0:
                await self.move_relative(0.0, 0.0, -dz, 0.3)

    async def land(self) -> None:
        self._check()
        if not self._flying:
            return
        self._setpoint = (HOVER, self.clock())
        h = self._state.latest.h_cm / 100.0 if self._state.latest else 1.0
        await self._motion("land", P.KINDS["land"].timeout_s, 1.0 + max(h, 0.0) / 0.5, "land", "land")
        self._flying = False

    async def hold(self) -> None:
        self._check()
        if not self._flying:
            return
        self._setpoint = (HOVER, self.clock())
        self._send_rc(HOVER)

    async def send_velocity(self, command: BodyVelocity) -> None:
        self._check_flying("send_velocity")
        self._setpoint = (command, self.clock())
        self._send_rc(command)

    def _send_rc(self, cmd: BodyVelocity) -> None:
        if not self._link.busy and self._link.is_open:
            self._link.send(P.rc_command(*cmd.as_tuple()))
            self.counters["rc_sent"] += 1

    async def move_relative(self, forward_m: float, right_m: float, down_m: float, speed_m_s: float) -> None:
        self._check_flying("move_relative")
        for n, v in (("forward_m", forward_m), ("right_m", right_m), ("down_m", down_m), ("speed_m_s", speed_m_s)):
            if not math.isfinite(v):
                raise CommandRejected(f"move_relative: {n} must be finite, got {v!r}")
        if not 0.0 < speed_m_s <= 2.0:
            raise CommandRejected(f"move_relative: speed {speed_m_s!r} m/s must be in (0, 2]")
        self._setpoint = (HOVER, self.clock())
        # The drone first comes to rest (so that the state can tell whether the move started); what it
        # drifts meanwhile, by its own odometry, is taken off the move.
        x0, y0, z0 = self._position
        yaw0 = math.radians(self._state.latest.yaw_deg) if self._state.latest else 0.0
        await self._settle(2.0)
        dn, de, dd = self._position[0] - x0, self._position[1] - y0, self._position[2] - z0
        c, sn = math.cos(yaw0), math.sin(yaw0)
        forward_m -= c * dn + sn * de
        right_m -= -sn * dn + c * de
        down_m -= dd
        if abs(dn) + abs(de) + abs(dd) > 0.01:
            log.info("drift while settling (%.2f, %.2f, %.2f) m taken off the move", dn, de, dd)
        commands = P.move_commands(forward_m, right_m, down_m, speed_m_s)
        if commands is None:
            await self._rc_move(forward_m, right_m, down_m, speed_m_s)
            return
        steps = [c for c in commands if not c.startswith("speed")]
        timeout = P.move_timeout_s(forward_m, right_m, down_m, speed_m_s) / len(steps)
        expected = (math.sqrt(forward_m ** 2 + right_m ** 2 + down_m ** 2) / (P.speed_cm_s(speed_m_s) / 100.0)) / len(steps)
        for c in commands:
            if c.startswith("speed"):
                await self._setup(c)
            else:
                await self._motion(c, timeout, expected, "move_relative", "move")
        self._setpoint = (HOVER, self.clock())

    async def _rc_move(self, forward_m: float, right_m: float, down_m: float, speed_m_s: float) -> None:
        """A move under the SDK's 20 cm: timed ``rc`` toward it, then hover."""
        dist = math.sqrt(forward_m ** 2 + right_m ** 2 + down_m ** 2)
        if dist < 0.01:
            return
        speed = min(speed_m_s, 0.2)
        k = speed / dist
        cmd = BodyVelocity(forward_m * k, right_m * k, down_m * k, 0.0)
        t_end = self.clock() + dist / speed
        while self.clock() < t_end:
            await self.send_velocity(cmd)
            await asyncio.sleep(min(0.1, max(0.0, t_end - self.clock())))
        await self.hold()
        await asyncio.sleep(0.5)

    async def turn(self, yaw_rad: float, rate_rad_s: float) -> None:
        """Turn with ``cw``/``ccw`` at the Tello's own rate (the SDK cannot set it; ``rate_rad_s`` is unused)."""
        self._check_flying("turn")
        if not math.isfinite(yaw_rad):
            raise CommandRejected(f"turn: yaw {yaw_rad!r} must be finite")
        self._setpoint = (HOVER, self.clock())
        for c in P.turn_commands(yaw_rad):
            deg = float(c.split()[1])
            await self._motion(c, P.turn_timeout_s(deg), deg / P.TURN_RATE_DEG_S, "turn", "turn")
        self._setpoint = (HOVER, self.clock())

    async def emergency_stop(self) -> None:
        self._check()
        for _ in range(3):  # no reply comes; repeating is harmless
            self._link.send("emergency")
        self._flying = False

    # -- the rc stream ----------------------------------------------------------------------------------
    async def _rc_loop(self) -> None:
        period = 1.0 / self.settings.rc_rate_hz
        while True:
            await asyncio.sleep(period)
            try:
                self._rc_tick()
            except Exception:  # the stream must never die; the dead-man below depends on it
                log.exception("rc stream tick failed")

    def _rc_tick(self) -> None:
        now = self.clock()
        if self._state.age_s() > self.settings.state_stale_s:
            if not self._stale_logged:
                log.warning("Tello state is stale (%.1f s old): telemetry is not current", self._state.age_s())
                self._stale_logged = True
        else:
            self._stale_logged = False
        if not self._flying or self._link.busy:
            return
        cmd, t_set = self._setpoint
        if cmd != HOVER and now - t_set > self.setpoint_timeout_s:
            log.warning("no velocity setpoint for %.2f s: dead-man stop (rc 0 0 0 0)", now - t_set)
            self.counters["deadman_stops"] += 1
            cmd = HOVER
            self._setpoint = (HOVER, now)
        self._send_rc(cmd)

    # -- sensing ----------------------------------------------------------------------------------------
    def _integrate(self, t: float, s: TelloState) -> None:
        if self._last_integrated is not None:
            dt = min(max(t - self._last_integrated, 0.0), 0.5)
            self._position[0] += s.vgx_dm_s * 0.1 * dt
            self._position[1] += s.vgy_dm_s * 0.1 * dt
        self._last_integrated = t
        self._position[2] = -s.h_cm / 100.0
        # landed on its own (auto-land after 15 s without commands, low battery): on the ground and still
        on_ground = s.h_cm <= 0 and s.tof_cm <= 20 and (s.vgx_dm_s, s.vgy_dm_s, s.vgz_dm_s) == (0, 0, 0)
        if self._flying and on_ground and not self._link.busy:
            self._ground_since = self._ground_since or t
            if t - self._ground_since > 1.5:
                log.warning("the Tello reports it is on the ground: it landed on its own")
                self._flying = False
        else:
            self._ground_since = None
        self._history.add(self.telemetry())

    def telemetry(self) -> Telemetry:
        s = self._state.latest
        if s is None:
            return Telemetry(time_s=self.clock(), flying=self._flying)
        yaw = math.radians(s.yaw_deg)
        vn, ve = s.vgx_dm_s * 0.1, s.vgy_dm_s * 0.1
        c, sn = math.cos(yaw), math.sin(yaw)
        return Telemetry(
            time_s=self._state.received_s or self.clock(),
            roll_rad=math.radians(s.roll_deg), pitch_rad=math.radians(s.pitch_deg), yaw_rad=yaw,
            position_ned_m=(self._position[0], self._position[1], self._position[2]),
            velocity_body_m_s=(c * vn + sn * ve, -sn * vn + c * ve, s.vgz_dm_s * 0.1),
            height_m=s.tof_m, battery_pct=float(s.bat_pct), flying=self._flying,
        )

    def telemetry_history(self, since_s: float) -> tuple[Telemetry, ...]:
        return self._history.since(since_s)

    async def frames(self) -> AsyncIterator[Frame]:  # type: ignore[override]
        self._check()
        if not self.settings.video:
            raise CommandRejected("this TelloVehicle was opened with video=False")
        last = 0
        timeout = self.settings.first_frame_timeout_s
        while True:
            f = await self._video.next_frame(last, timeout if last else min(timeout, 3.0))
            if f is None and last == 0 and not self._link.busy:
                log.warning("no video yet: sending streamon again")
                with contextlib.suppress(VehicleTimeout, CommandRejected):
                    await self._setup("streamon")
                f = await self._video.next_frame(last, timeout)
            if f is None:
                raise VehicleTimeout(f"no video frame from the Tello for {timeout:.1f} s: check that UDP "
                                     f"{self.settings.video_port} is not firewalled; land and restart the stream")
            last = f.seq
            timeout = self.settings.frame_timeout_s
            yield Frame(image=f.image, time_s=f.time_s - self.settings.video_latency_s, seq=f.seq)


def open_tello(rest: str, *, camera: str | None = None, config: Any = None, **options: Any) -> TelloVehicle:
    """``tello[://HOST[:PORT]]`` with options ``state_port``, ``video_port``, ``local_host``,
    ``local_command_port``, ``rc_rate_hz``, ``setpoint_timeout_s``, ``video``, ``video_latency_s``
    (see :class:`TelloSettings`)."""
    from vehicles.urls import parse_bool, parse_number

    if camera is not None:
        raise ConfigError(f"the Tello streams its own camera; --camera {camera!r} is for vehicles without one")
    kwargs: dict[str, Any] = {}
    if rest:
        host, sep, port = rest.partition(":")
        if host:
            kwargs["host"] = host
        if sep:
            kwargs["command_port"] = parse_number("port", port, int, 1, 65535)
    ints = {"state_port": (1, 65535), "video_port": (1, 65535), "local_command_port": (0, 65535)}
    floats = {"rc_rate_hz": (2.0, 50.0), "setpoint_timeout_s": (0.05, 10.0), "video_latency_s": (0.0, 2.0)}
    for key, value in options.items():
        if key in ints:
            kwargs[key] = parse_number(key, value, int, *ints[key])
        elif key in floats:
            kwargs[key] = parse_number(key, value, float, *floats[key])
        elif key == "local_host":
            kwargs[key] = str(value)
        elif key == "video":
            kwargs[key] = parse_bool(key, value)
        else:
            raise ConfigError(f"unknown option {key!r} for tello; known: {', '.join([*ints, *floats, 'local_host', 'video'])}")
    return TelloVehicle(TelloSettings(**kwargs), camera=getattr(config, "camera", None))


__all__ = ["TelloSettings", "TelloVehicle", "open_tello"]
