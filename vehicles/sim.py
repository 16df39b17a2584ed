"""The embedded SITL vehicle: :class:`vehicles.base.Vehicle` over an in-process :class:`sitl.world.World`.

    from vehicles.sim import SimVehicle

    async with SimVehicle("paper-1") as v:          # a scenario name, a TOML path or a Scenario
        await v.takeoff()
        async for frame in v.frames():             # frame.time_s = exposure time (sim clock)
            ...; await v.send_velocity(BodyVelocity(0.3, 0, 0, 0))
        v.truth.collisions, v.truth.min_clearance_m, v.truth.passed_through

**Lockstep.**  Simulated time advances only inside the vehicle's calls; nothing runs in the background
(a lockstep :class:`sitl.runner.WorldRunner` steps the world).

* :meth:`SimVehicle.frames` steps the world (with the current setpoint) until the next frame is *delivered*
  and yields it.  A frame exposed at ``t`` (``Frame.time_s = t``) is delivered at
  ``t + camera.latency_s`` (+ jitter), so a consumer sees frames that are ``latency_s`` old on
  :meth:`clock`.  Frames are rendered only while at least one ``frames()`` iterator is open
  (streaming on), at the camera rate, also during moves.  Each pull yields the newest delivered frame not
  yet yielded (``vehicles.base`` contract): frames a consumer missed while it was busy (a move, or in
  realtime mode its own processing) are dropped and show up as gaps in ``Frame.seq``.  If the camera
  delivers nothing for :data:`FRAME_TIMEOUT_S` of sim time, ``frames()`` raises :class:`VehicleTimeout`.
* :meth:`SimVehicle.takeoff`, :meth:`land`, :meth:`move_relative` and :meth:`turn` step until done.
* :meth:`SimVehicle.send_velocity` and :meth:`hold` only set the setpoint at the current sim time; the
  dead-man timer (:attr:`setpoint_timeout_s`, sim time) switches to position hold when no new setpoint
  arrives in time.
* :meth:`clock` is the sim time.  With ``realtime=True`` sim time is anchored to the wall clock at
  ``connect()``: stepping sleeps when it gets ahead, and ``frames()``, ``send_velocity``, ``hold`` and
  ``emergency_stop`` first step flat out to the wall clock when behind, so time the caller spends between
  calls (e.g. vision processing) passes for the vehicle too, as on a real one (frames exposed meanwhile are
  skipped; ``telemetry()`` is not stepped and may be that much older).
  Otherwise it runs as fast as it can.
  Either way it yields to the event loop every ``yield_every_s`` of sim time so that other tasks and
  cancellation work.

Leaving an ``async for`` over ``frames()`` with ``break`` closes the iterator (and stops rendering) only when
the event loop finalises it; wrap it in ``contextlib.aclosing(vehicle.frames())`` to close it at once.

If several tasks use the vehicle at once, one steps and the others wait: a ``frames()`` consumer waiting
while a move steps receives the frames the move produces.  A newer command (any, also ``send_velocity`` or
``hold``) interrupts a running ``move_relative``/``turn``/``takeoff``/``land`` (which then raises
:class:`CommandRejected`).

**Errors** (``vehicles.base``): :class:`NotFlying` for flight commands on the ground;
:class:`CommandRejected` for impossible arguments, take-off while flying and interrupted moves;
:class:`VehicleTimeout` when a move does not finish or the scenario's ``time_limit_s`` is reached (landing
and emergency stop still work after it); :class:`VehicleConnectionError` when used before ``connect()``
or after ``close()``.

**Telemetry** is the vehicle's own view: ``position_ned_m`` and ``yaw_rad`` are odometry (drifting) in the
frame the vehicle was switched on in (origin where it stood on the floor, x along its initial heading, like
the Tello's), ``velocity_body_m_s`` the odometry's velocity in the level frame, roll and pitch from the IMU
(true), ``height_m`` the downward range (body centre above whatever is below, 3 mm noise), a battery that
drains in 13 minutes of flight.

**Truth** for scoring: :attr:`world` (the :class:`sitl.world.World`), :attr:`truth`
(:class:`sitl.world.Truth`: ``collisions``, ``min_clearance_m``, ``inside_box``, ``entered``,
``passed_through`` ...), :meth:`true_pose`, :meth:`entrance_view` (true entrance corners in the camera).
"""

from __future__ import annotations

import asyncio
import collections
import math
from pathlib import Path
from typing import AsyncIterator, Callable

from companion.config import CameraModel, CameraMount
from companion.errors import ConfigError
from sitl.runner import ActionStatus, RunResult, VehicleState, WorldRunner
from sitl.scenarios import Scenario, resolve
from sitl.world import EntranceView, RenderedFrame, TruePose, Truth, World
from vehicles.base import (
    BodyVelocity,
    CommandRejected,
    Frame,
    NotFlying,
    PassageGeometry,
    Telemetry,
    TelemetryLog,
    Vehicle,
    VehicleConnectionError,
    VehicleTimeout,
)

__all__ = ["SimVehicle"]

#: Sim seconds without a delivered frame after which ``frames()`` raises VehicleTimeout.
FRAME_TIMEOUT_S = 3.0
#: Sim seconds between the rows of :meth:`SimVehicle.telemetry_history` (an autopilot's attitude stream).
TELEMETRY_PERIOD_S = 0.01


class SimVehicle(Vehicle):
    """The SITL world as a :class:`vehicles.base.Vehicle` (see the module docstring).

    ``scenario``: a :class:`sitl.scenarios.Scenario`, a built-in or packaged name (``paper-1``) or a TOML
    path (it must resolve to exactly one scenario).  ``render=False`` gives a vehicle without a camera
    (``frames()`` raises).  ``frame_buffer`` bounds the frames in flight (exposed, not yet delivered).
    The world is stepped by a lockstep :class:`sitl.runner.WorldRunner` (:attr:`runner`).
    """

    def __init__(self, scenario: Scenario | str | Path, *, realtime: bool = False, render: bool = True,
                 frame_buffer: int = 16, setpoint_timeout_s: float = 0.5, yield_every_s: float = 0.02,
                 trace_every: int = 25) -> None:
        if not isinstance(scenario, Scenario):
            found = resolve(str(scenario))
            if len(found) != 1:
                raise ConfigError(f"scenario {scenario!r} names {len(found)} scenarios; pick one "
                                  f"(e.g. {found[0].name!r})")
            scenario = found[0]
        self.scenario: Scenario = scenario
        self.realtime = bool(realtime)
        self.setpoint_timeout_s = float(setpoint_timeout_s)
        self.yield_every_s = float(yield_every_s)
        self._world = World(scenario, render=render, frame_buffer=frame_buffer, trace_every=trace_every)
        self._runner = WorldRunner(self._world, realtime=self.realtime, yield_every_s=self.yield_every_s)
        self._delivered: collections.deque[RenderedFrame] = collections.deque(maxlen=max(1, frame_buffer))
        self._runner.add_frame_listener(self._on_frame)
        self._history = TelemetryLog()
        self._runner.add_state_listener(lambda st: self._history.add(_telemetry_of(st)), TELEMETRY_PERIOD_S)
        self._lock = asyncio.Lock()
        self._event = asyncio.Event()
        self._connected = False
        self._closed = False
        self._streams = 0
        self._waiting = 0

    @classmethod
    def from_name(cls, name: str, **kwargs) -> "SimVehicle":
        """``SimVehicle(name, **kwargs)``: a vehicle for a built-in/packaged scenario name or a TOML path."""
        return cls(name, **kwargs)

    def _on_frame(self, frame: RenderedFrame) -> None:
        self._delivered.append(frame)
        self._event.set()

    # -- identity and truth ----------------------------------------------------------------------------
    @property
    def name(self) -> str:
        return f"sim {self.scenario.name}"

    #: A simulated vehicle that falls hurts nobody: a second signal may cut its motors.
    emergency_stop_safe = True

    @property
    def camera(self) -> CameraModel:
        return self.scenario.camera.model

    @property
    def camera_mount(self) -> CameraMount:
        cam = self.scenario.camera
        return CameraMount(cam.tilt_rad, cam.offset_m)

    @property
    def passage_geometry(self) -> PassageGeometry:
        return PassageGeometry(window=self.scenario.window, box=self.scenario.box.shape)

    @property
    def world(self) -> World:
        return self._world

    @property
    def runner(self) -> WorldRunner:
        return self._runner

    @property
    def truth(self) -> Truth:
        return self._world.truth

    def true_pose(self) -> TruePose:
        return self._world.pose()

    def entrance_view(self, side: str | None = None) -> EntranceView:
        """The true projection of the entrance corners into the camera now (for scoring vision)."""
        return self._world.project_entrance(side)

    @property
    def flying(self) -> bool:
        return self._runner.flying

    # -- life cycle -----------------------------------------------------------------------------------
    async def connect(self) -> None:
        if self._closed:
            raise VehicleConnectionError("this SimVehicle is closed; create a new one")
        self._connected = True
        if self._world.render_enabled and self._world.camera.renderer is None:
            # Create the renderer (GL context) now: made on the first frame instead, it held the event loop
            # for 1-4 s at the start of SEARCH (signals waited, and a realtime vehicle coasted meanwhile).
            self._world.render_clean()
        if self.realtime:
            self._runner.anchor()

    async def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._connected = False
        self._runner.close()
        self._event.set()

    def _check(self) -> None:
        if self._closed:
            raise VehicleConnectionError("the SimVehicle is closed")
        if not self._connected:
            raise VehicleConnectionError("the SimVehicle is not connected: call connect() or use 'async with'")

    def _check_flying(self, what: str) -> None:
        self._check()
        if not self.flying:
            raise NotFlying(f"{what}: the vehicle is on the ground (mode {self._world.autopilot.mode.value}); "
                            f"take off first")

    # -- stepping ---------------------------------------------------------------------------------------
    async def _run(self, done: Callable[[], bool], max_time_s: float, *, limit: bool = True,
                   interrupted: Callable[[], bool] | None = None) -> bool:
        """Step the world until ``done()``; False if ``max_time_s`` of sim time passed first.  Caller holds
        the lock."""
        try:
            res = await self._runner.run_until(
                done, max_time_s, time_limit_s=self.scenario.time_limit_s if limit else math.inf,
                interrupted=interrupted)
        finally:
            self._event.set()
        if res is RunResult.INTERRUPTED:
            raise CommandRejected("interrupted by a newer command")
        if res is RunResult.TIME_LIMIT:
            raise VehicleTimeout(f"scenario time limit ({self.scenario.time_limit_s} s of sim time) reached; land")
        if res is RunResult.CLOSED:
            raise VehicleConnectionError("the SimVehicle was closed")
        return res is RunResult.DONE

    async def _catch_up(self) -> None:
        """Realtime mode: step to the wall clock before acting (time spent by the caller passed)."""
        if not self.realtime or self._lock.locked() or self._waiting:
            return
        target = self._runner.wall_target_s()
        if self._world.time_s < target - self._world.control_dt:
            async with self._lock:
                await self._run(lambda: self._world.time_s >= target - 1e-9, target - self._world.time_s + 1.0)

    async def _command(self, start: Callable[[], int], max_time_s: float, what: str, *,
                       limit: bool = True) -> None:
        self._waiting += 1
        try:
            await self._lock.acquire()
        finally:
            self._waiting -= 1
        r = self._runner
        try:
            aid = start()
            ok = await self._run(lambda: r.action_status(aid) is not ActionStatus.RUNNING, max_time_s,
                                 limit=limit, interrupted=lambda: r.action_status(aid) is ActionStatus.INTERRUPTED)
            if r.action_status(aid) is ActionStatus.INTERRUPTED:
                raise CommandRejected(f"{what}: interrupted by a newer command")
        finally:
            self._lock.release()
            self._event.set()
        if not ok:
            raise VehicleTimeout(f"{what} did not finish within {max_time_s:.1f} s of sim time")

    # -- flight -------------------------------------------------------------------------------------------
    async def takeoff(self, height_m: float | None = None) -> None:
        self._check()
        if self.flying:
            raise CommandRejected("takeoff: already flying")
        if height_m is not None and not (math.isfinite(height_m) and 0.1 <= height_m
                                         < self.scenario.room.height_m - 0.1):
            raise CommandRejected(f"takeoff: height {height_m!r} m is outside 0.1 .. "
                                  f"{self.scenario.room.height_m - 0.1} m")
        await self._command(lambda: self._runner.takeoff(height_m), 15.0, "takeoff")

    async def land(self) -> None:
        self._check()
        if not self.flying:
            return
        await self._command(self._runner.land, 60.0, "land", limit=False)

    async def hold(self) -> None:
        self._check()
        if not self.flying:
            return
        await self._catch_up()
        self._runner.hold()

    async def send_velocity(self, command: BodyVelocity) -> None:
        self._check_flying("send_velocity")
        await self._catch_up()
        self._check_flying("send_velocity")
        self._runner.velocity(command.forward_m_s, command.right_m_s, command.down_m_s,
                              command.yaw_rate_rad_s, timeout_s=self.setpoint_timeout_s)

    async def move_relative(self, forward_m: float, right_m: float, down_m: float, speed_m_s: float) -> None:
        self._check_flying("move_relative")
        for n, v in (("forward_m", forward_m), ("right_m", right_m), ("down_m", down_m)):
            if not math.isfinite(v):
                raise CommandRejected(f"move_relative: {n} must be finite, got {v!r}")
        vmax = self.scenario.vehicle.max_speed_m_s
        if not (math.isfinite(speed_m_s) and 0.0 < speed_m_s <= vmax):
            raise CommandRejected(f"move_relative: speed {speed_m_s!r} m/s must be in (0, {vmax}]")
        dist = math.sqrt(forward_m ** 2 + right_m ** 2 + down_m ** 2)
        await self._command(lambda: self._runner.move(forward_m, right_m, down_m, speed_m_s),
                            3.0 * dist / speed_m_s + 10.0, "move_relative")

    async def turn(self, yaw_rad: float, rate_rad_s: float) -> None:
        self._check_flying("turn")
        rmax = self.scenario.vehicle.max_yaw_rate_rad_s
        if not math.isfinite(yaw_rad):
            raise CommandRejected(f"turn: yaw {yaw_rad!r} must be finite")
        if not (math.isfinite(rate_rad_s) and 0.0 < abs(rate_rad_s) <= rmax + 1e-9):
            raise CommandRejected(f"turn: rate {rate_rad_s!r} rad/s must be in (0, {rmax:.3f}]")
        # any angle: 2 pi is a full turn (the autopilot counts the turn down on its odometry yaw)
        await self._command(lambda: self._runner.turn(yaw_rad, abs(rate_rad_s)),
                            3.0 * abs(yaw_rad) / abs(rate_rad_s) + 10.0, "turn")

    async def emergency_stop(self) -> None:
        self._check()
        await self._catch_up()
        self._runner.estop()

    # -- sensing ----------------------------------------------------------------------------------------
    def telemetry(self) -> Telemetry:
        return _telemetry_of(self._runner.state())

    def telemetry_history(self, since_s: float) -> tuple[Telemetry, ...]:
        return self._history.since(since_s)

    def clock(self) -> float:
        return self._world.time_s

    async def frames(self) -> AsyncIterator[Frame]:  # type: ignore[override]
        """The newest delivered frame on each pull (see the module docstring for the timing)."""
        self._check()
        w = self._world
        if not w.render_enabled:
            raise CommandRejected("this SimVehicle was created with render=False: it has no camera")
        self._streams += 1
        self._runner.streaming = True
        cam = self.scenario.camera
        wait_max = max(FRAME_TIMEOUT_S, 3.0 / cam.fps + cam.latency_s + cam.latency_jitter_s)
        try:
            while True:
                if self.realtime:
                    await self._catch_up()
                if self._delivered:
                    f = self._delivered.pop()   # the newest; older undelivered-to-us frames are skipped
                    self._delivered.clear()
                    yield Frame(image=f.image, time_s=f.time_s, seq=f.seq)
                    continue
                self._check()
                if self._lock.locked() or self._waiting:
                    # another task is stepping or about to (a move): its frames arrive through the event
                    self._event.clear()
                    await self._event.wait()
                    continue
                async with self._lock:
                    got = await self._run(lambda: bool(self._delivered), wait_max)
                if not got and not self._delivered:
                    raise VehicleTimeout(f"the camera delivered no frame for {wait_max:.1f} s of sim time")
        finally:
            self._streams -= 1
            if self._streams <= 0:
                self._streams = 0
                self._runner.streaming = False


def _telemetry_of(s: VehicleState) -> Telemetry:
    """What the vehicle reports of a runner state: the true attitude, its own odometry and status."""
    p = s.pose
    return Telemetry(
        time_s=s.time_s,
        roll_rad=p.roll_rad,
        pitch_rad=p.pitch_rad,
        yaw_rad=s.odometry_yaw_rad,
        position_ned_m=s.odometry_position_m,
        velocity_body_m_s=s.odometry_velocity_m_s,
        height_m=s.height_m,
        battery_pct=s.battery_pct,
        flying=s.flying,
    )
