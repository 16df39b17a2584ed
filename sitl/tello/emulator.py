"""A DJI Tello on loopback: the Tello SDK over real UDP, flying the SITL world paced to the wall clock.

    python -m sitl.tello [--host 127.0.0.2] [--port 8889] [--state-port 8890] [--video-port 11111]
                         [--scenario paper-1] [--sdk 2.0] [--fault command=loss=0.3,reorder=0.2] ...

As far as a client can tell it is a drone: it answers on ``host:port`` to whatever address sent the
command; after ``command`` it sends state at 10 Hz in the firmware's text format (SDK 1.3 or 2.0) from
``host`` to the client's IP at ``state_port``, and after ``streamon`` H.264 at 960 x 720, 30 fps to
``video_port`` (:mod:`sitl.tello.video`).  Motions (takeoff, land, moves, ``go``, turns) reply ``ok``
when they end; a motion command while one runs gets ``error Not joystick``; arguments outside the SDK's
ranges get ``out of range``; ``rc`` gets no reply and latches; ``emergency`` cuts the motors without a
reply; ``stop`` hovers; reads answer in the drone's formats (``height?`` in dm, ``tof?`` in mm);
unknown commands get ``unknown command: X``.  With no command for 15 s in flight it lands by itself.
Faults (:mod:`sitl.faults`) apply per port: ``command`` (commands in: loss, delay, reordering;
replies out: all of them), ``state`` and ``video`` (out).

Ground truth (collisions, clearance, passed through) is printed as one JSON line when it exits
(SIGINT/SIGTERM) and written to ``--truth FILE``; a client learns nothing the drone would not tell it.
"""

from __future__ import annotations

import asyncio
import collections
import logging
import math
import re
import time
from dataclasses import dataclass, field
from typing import Any

from companion.errors import InvalidArgument
from sitl.faults import FaultPlan, FaultSpec
from sitl.runner import ActionStatus, LatestFrame, VehicleState, WorldRunner

log = logging.getLogger(__name__)

#: The drone lands on its own after this long without a command in flight.
AUTO_LAND_S = 15.0
#: Yaw rate of cw/ccw (the SDK cannot set it).
TURN_RATE_DEG_S = 60.0
#: Metres per second at rc 100, and radians per second at rc 100 (the companion's calibration).
RC_FULL_SCALE_M_S = 1.0
RC_FULL_SCALE_RAD_S = math.radians(100.0)
_MOVES = {"forward": (1, 0, 0), "back": (-1, 0, 0), "right": (0, 1, 0), "left": (0, -1, 0),
          "down": (0, 0, 1), "up": (0, 0, -1)}
_INT = re.compile(r"^-?\d+$")


@dataclass
class EmulatorStats:
    commands: int = 0
    rc: int = 0
    replies: int = 0
    state_sent: int = 0
    motions: list[str] = field(default_factory=list)   # every motion command executed, in order
    received: collections.deque = field(default_factory=lambda: collections.deque(maxlen=500))  # recent texts
    auto_lands: int = 0


def format_state(st: VehicleState, sdk: str, temp_c: int = 60) -> bytes:
    """The state datagram a Tello with firmware ``sdk`` ("1.3" or "2.0") sends for ``st``."""
    yaw = st.odometry_yaw_rad
    f, r, d = st.odometry_velocity_m_s
    c, s = math.cos(yaw), math.sin(yaw)
    vgx, vgy, vgz = (round((c * f - s * r) * 10), round((s * f + c * r) * 10), round(d * 10))
    h = round(-st.odometry_position_m[2] * 100)
    tof = 6553 if st.height_m is None else max(10, round(st.height_m * 100))
    ax, ay, az = (x / 9.80665 * 1000.0 for x in st.specific_force_body_m_s2)
    yaw_deg = round(math.degrees(math.atan2(math.sin(yaw), math.cos(yaw))))
    text = (f"pitch:{round(math.degrees(st.pose.pitch_rad))};roll:{round(math.degrees(st.pose.roll_rad))};"
            f"yaw:{yaw_deg};vgx:{vgx};vgy:{vgy};vgz:{vgz};templ:{temp_c};temph:{temp_c + 3};tof:{tof};h:{h};"
            f"bat:{int(st.battery_pct)};baro:{100.0 - st.odometry_position_m[2]:.2f};time:{int(st.flight_time_s)};"
            f"agx:{ax:.2f};agy:{ay:.2f};agz:{az:.2f};\r\n")
    if sdk != "1.3":
        text = "mid:-1;x:-100;y:-100;z:-100;mpry:-1,-1,-1;" + text
    return text.encode("ascii")


def _send(transport: asyncio.DatagramTransport | None, data: bytes, addr) -> None:
    """Send unless the transport closed meanwhile (delayed datagrams outlive a stopped emulator)."""
    if transport is not None and not transport.is_closing():
        transport.sendto(data, addr)


class _Port(asyncio.DatagramProtocol):
    def __init__(self, emulator: "TelloEmulator"):
        self.emulator = emulator

    def datagram_received(self, data: bytes, addr) -> None:  # type: ignore[override]
        self.emulator._incoming(data, addr)

    def error_received(self, exc: Exception) -> None:
        log.debug("command port: %s", exc)


class TelloEmulator:
    """See the module docstring.  ``faults``: port name (command, command_in, state, video) -> spec."""

    def __init__(self, scenario: Any = "paper-1", *, host: str = "127.0.0.1", port: int = 8889,
                 state_port: int = 8890, video_port: int = 11111, sdk: str = "2.0",
                 faults: dict[str, FaultSpec] | None = None, seed: int = 0, video: bool = True,
                 auto_land_s: float = AUTO_LAND_S):
        from sitl.scenarios import Scenario, resolve
        from sitl.world import World

        if not isinstance(scenario, Scenario):
            found = resolve(str(scenario))
            scenario = found[0]
        if sdk not in ("1.3", "2.0"):
            raise InvalidArgument(f"sdk must be 1.3 or 2.0, got {sdk!r}")
        self.scenario = scenario
        self.host, self.port, self.state_port, self.video_port = host, port, state_port, video_port
        self.sdk = sdk
        self.auto_land_s = auto_land_s
        faults = dict(faults or {})
        cmd = faults.get("command", FaultSpec())
        self._plans = {
            "command_in": FaultPlan(faults.get("command_in", FaultSpec(loss=cmd.loss, delay_s=cmd.delay_s,
                                    jitter_s=cmd.jitter_s, reorder=cmd.reorder, reorder_s=cmd.reorder_s)), seed),
            "command": FaultPlan(cmd, seed + 1),
            "state": FaultPlan(faults.get("state", FaultSpec()), seed + 2),
        }
        self.runner = WorldRunner(World(scenario, render=video))
        self.stats = EmulatorStats()
        self.client: tuple[str, int] | None = None
        self.speed_cm_s = 100
        self._video_enabled = video
        self._frames = LatestFrame()
        self._sender = None
        if video:
            from sitl.tello.video import VideoSender

            self.runner.add_frame_listener(self._frames.put)
            vplan = FaultPlan(faults["video"], seed + 3) if "video" in faults else None
            self._sender = VideoSender(self._frames, host, vplan, fps=scenario.camera.fps)
        self._transport: asyncio.DatagramTransport | None = None
        self._state_sock: asyncio.DatagramTransport | None = None
        self._tasks: list[asyncio.Task] = []
        self._motion: asyncio.Task | None = None
        self._last_command_s = time.monotonic()
        self._stopped = asyncio.Event()

    # -- life cycle -------------------------------------------------------------------------------------
    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        self._transport, _ = await loop.create_datagram_endpoint(lambda: _Port(self), local_addr=(self.host, self.port))
        self._state_sock, _ = await loop.create_datagram_endpoint(asyncio.DatagramProtocol,
                                                                  local_addr=(self.host, 0))
        self.runner.start()
        if self._sender is not None:
            self._sender.start()
        self._tasks = [asyncio.create_task(self._state_loop()), asyncio.create_task(self._watchdog())]
        log.info("Tello emulator on %s:%d (state -> :%d, video -> :%d, SDK %s, scenario %s)", self.host,
                 self.port, self.state_port, self.video_port, self.sdk, self.scenario.name)

    @property
    def bound_port(self) -> int:
        assert self._transport is not None
        return self._transport.get_extra_info("sockname")[1]

    async def stop(self) -> None:
        for t in self._tasks + ([self._motion] if self._motion else []):
            t.cancel()
        for t in self._tasks:
            try:
                await t
            except BaseException:
                pass
        if self._sender is not None:
            self._sender.stop()
        for tr in (self._transport, self._state_sock):
            if tr is not None:
                tr.close()
        self.runner.close()

    def truth(self) -> dict[str, Any]:
        tr = self.runner.world.truth
        return {"collisions": len(tr.collisions), "collision_surfaces": sorted({c.surface for c in tr.collisions}),
                "min_clearance_m": round(float(tr.min_clearance_m), 4), "passed_through": bool(tr.passed_through),
                "motions": list(self.stats.motions), "auto_lands": self.stats.auto_lands,
                "commands": self.stats.commands, "rc": self.stats.rc,
                "video_frames": self._sender.frames_sent if self._sender else 0,
                "flying": self.runner.flying, "sim_time_s": round(self.runner.time_s, 3)}

    # -- datagrams --------------------------------------------------------------------------------------
    def _schedule(self, plan: FaultPlan, data: bytes, action) -> None:
        loop = asyncio.get_running_loop()
        for delay, d in plan.plan(data):
            if delay <= 0:
                action(d)
            else:
                loop.call_later(delay, action, d)

    def _incoming(self, data: bytes, addr) -> None:
        self._schedule(self._plans["command_in"], data, lambda d: self._handle(d, addr))

    def _reply(self, text: str, addr) -> None:
        if self._transport is None or self._transport.is_closing():
            return
        self.stats.replies += 1
        self._schedule(self._plans["command"], text.encode("ascii"), lambda d: _send(self._transport, d, addr))

    def _handle(self, data: bytes, addr) -> None:
        try:
            text = data.decode("ascii").strip()
        except UnicodeDecodeError:
            return  # the drone ignores what it cannot read
        if not text:
            return
        self._last_command_s = time.monotonic()
        if text == "command":
            self.client = addr
            self._reply("ok", addr)
            return
        if self.client is None or addr[0] != self.client[0]:
            return  # not in SDK mode for this sender: silence
        self.client = addr
        self.stats.commands += 1
        self.stats.received.append(text)
        word, *args = text.split()
        try:
            reply = self._dispatch(word.lower(), args, addr)
        except Exception:  # never let a command crash the drone
            log.exception("command %r failed", text)
            reply = "error"
        if reply is not None:
            self._reply(reply, addr)

    # -- commands ---------------------------------------------------------------------------------------
    def _dispatch(self, word: str, args: list[str], addr) -> str | None:
        r = self.runner
        busy = self._motion is not None and not self._motion.done()
        if word == "rc":
            self.stats.rc += 1
            if len(args) != 4 or not all(_INT.match(a) for a in args) or not all(-100 <= int(a) <= 100 for a in args):
                return None
            if r.flying and not busy:
                a, b, c, d = (int(x) for x in args)
                k = RC_FULL_SCALE_M_S / 100.0
                r.velocity(b * k, a * k, -c * k, d * RC_FULL_SCALE_RAD_S / 100.0, timeout_s=self.auto_land_s)
            return None
        if word == "emergency":
            r.estop()
            return None
        if word in ("streamon", "streamoff"):
            if self._sender is None:
                return "error"
            on = word == "streamon"
            self._sender.target = (addr[0], self.video_port)
            self._sender.enabled = on
            r.streaming = on
            return "ok"
        if word == "keepalive":  # undocumented, sent by DJITelloPy's send_keepalive()
            return "ok"
        if word == "stop":
            if self._motion is not None:
                self._motion.cancel()
            if r.flying:
                r.hold()
            return "ok"
        if word == "speed" and args:
            v = self._int(args[0])
            if v is None or not 10 <= v <= 100:
                return "out of range"
            self.speed_cm_s = v
            return "ok"
        if word.endswith("?"):
            return self._read(word)
        if word in ("takeoff", "land") or word in _MOVES or word in ("cw", "ccw", "go"):
            if busy:
                return "error Not joystick"
            return self._start_motion(word, args, addr)
        if word in ("flip", "curve", "jump", "mon", "moff", "mdirection", "wifi", "ap", "port"):
            return "error"
        return f"unknown command: {' '.join([word, *args])}"

    @staticmethod
    def _int(text: str) -> int | None:
        return int(text) if _INT.match(text) else None

    def _start_motion(self, word: str, args: list[str], addr) -> str | None:
        r = self.runner
        st = r.state()
        if word == "takeoff":
            if st.flying:
                return "error"
            if st.battery_pct < 10:
                return "error Motor stop"
            aid, timeout = r.takeoff(), 20.0
        elif not st.flying:
            return "error"
        elif word == "land":
            aid, timeout = r.land(), 20.0
        elif word in _MOVES:
            x = self._int(args[0]) if len(args) == 1 else None
            if x is None or not 20 <= x <= 500:
                return "out of range"
            f, rt, d = (c * x / 100.0 for c in _MOVES[word])
            aid, timeout = r.move(f, rt, d, self.speed_cm_s / 100.0), 3.0 * x / self.speed_cm_s + 10.0
        elif word in ("cw", "ccw"):
            x = self._int(args[0]) if len(args) == 1 else None
            if x is None or not 1 <= x <= 360:
                return "out of range"
            yaw = math.radians(x) * (1 if word == "cw" else -1)
            aid, timeout = r.turn(yaw, math.radians(TURN_RATE_DEG_S)), 3.0 * x / TURN_RATE_DEG_S + 10.0
        else:  # go x y z speed (x forward, y left, z up)
            vals = [self._int(a) for a in args] if len(args) == 4 else [None]
            if any(v is None for v in vals):
                return "error"
            x, y, z, sp = vals  # type: ignore[misc]
            lo = 20 if self.sdk == "1.3" else -500
            if not all(lo <= v <= 500 for v in (x, y, z)) or not 10 <= sp <= 100 or \
                    all(-20 <= v <= 20 for v in (x, y, z)):
                return "out of range"
            dist = math.sqrt(x * x + y * y + z * z)
            aid, timeout = r.move(x / 100.0, -y / 100.0, -z / 100.0, sp / 100.0), 3.0 * dist / sp + 10.0
        self.stats.motions.append(" ".join([word, *args]))
        self._motion = asyncio.create_task(self._finish_motion(aid, timeout, addr))
        return None

    async def _finish_motion(self, aid: int, timeout_s: float, addr) -> None:
        status = await self.runner.wait_action(aid, timeout_s)
        self._last_command_s = time.monotonic()
        if status is ActionStatus.DONE:
            self._reply("ok", addr)
        elif status is ActionStatus.RUNNING:
            self.runner.hold()
            self._reply("error Run timeout", addr)
        # interrupted (stop, emergency): no reply

    def _read(self, word: str) -> str:
        st = self.runner.state()
        h = -st.odometry_position_m[2]
        sf = [x / 9.80665 * 1000.0 for x in st.specific_force_body_m_s2]
        answers = {
            "battery?": f"{int(st.battery_pct)}",
            "speed?": f"{float(self.speed_cm_s):.1f}",
            "time?": f"{int(st.flight_time_s)}s",
            "height?": f"{max(0, round(h * 10))}dm",
            "temp?": "60~63C",
            "attitude?": f"pitch:{round(math.degrees(st.pose.pitch_rad))};roll:{round(math.degrees(st.pose.roll_rad))};"
                         f"yaw:{round(math.degrees(st.odometry_yaw_rad))};",
            "baro?": f"{100.0 + h:.2f}",
            "acceleration?": f"agx:{sf[0]:.2f};agy:{sf[1]:.2f};agz:{sf[2]:.2f};",
            "tof?": f"{6553 if st.height_m is None else max(100, round(st.height_m * 1000))}mm",
            "wifi?": "90",
            "sn?": "0TQZEMULATOR01",
        }
        if self.sdk != "1.3":
            answers["sdk?"] = "20"
        return answers.get(word, f"unknown command: {word}")

    # -- background -------------------------------------------------------------------------------------
    async def _state_loop(self) -> None:
        period = 0.1
        next_t = time.monotonic()
        while True:
            next_t += period
            await asyncio.sleep(max(0.0, next_t - time.monotonic()))
            client, sock = self.client, self._state_sock
            if client is None or sock is None:
                continue
            try:
                data = format_state(self.runner.state(), self.sdk)
            except Exception:
                log.exception("state snapshot failed")
                continue
            target = (client[0], self.state_port)
            self._schedule(self._plans["state"], data, lambda d: _send(sock, d, target))
            self.stats.state_sent += 1

    async def _watchdog(self) -> None:
        while True:
            await asyncio.sleep(0.25)
            busy = self._motion is not None and not self._motion.done()
            if self.runner.flying and not busy and time.monotonic() - self._last_command_s > self.auto_land_s:
                log.warning("no command for %.0f s: auto-land", self.auto_land_s)
                self.stats.auto_lands += 1
                self._last_command_s = time.monotonic()
                self.runner.land()


__all__ = ["AUTO_LAND_S", "EmulatorStats", "TelloEmulator", "format_state"]
